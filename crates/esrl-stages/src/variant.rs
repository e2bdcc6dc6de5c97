//! [`Variant`]: what the paper names a training run by (DQN, EID^G_DQN, EPR^R_DDQN, ...), as
//! one type that prints and parses the paper's name and gives the file-name form, the
//! settings and the family, so sweeps, `compare`, `reproduce` and the claims table agree.

use crate::config::StageKind;
use esrl_check::Property;
use esrl_learn::Algo;

/// An algorithm with its evaluation stages and, with stages, their objective.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Variant {
    /// The learner.
    pub algo: Algo,
    /// The evaluation stages (none for a baseline).
    pub stages: StageKind,
    /// The stages' objective (G: goal, R: return); `None` exactly when there are no stages.
    pub objective: Option<Property>,
}

/// The algorithm families of the paper's grid: a baseline and the variants built on it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// DQN, DQNPR and DQN with stages.
    Dqn,
    /// Dueling DQN and its stage variants.
    Ddqn,
    /// A2C and its stage variants.
    A2c,
}

impl Family {
    /// Every family, in the grid's order.
    pub const ALL: [Family; 3] = [Family::Dqn, Family::Ddqn, Family::A2c];

    /// `dqn`, `ddqn` or `a2c`, as `esrl reproduce --families` takes it.
    pub fn as_str(self) -> &'static str {
        match self {
            Family::Dqn => "dqn",
            Family::Ddqn => "ddqn",
            Family::A2c => "a2c",
        }
    }
}

impl std::str::FromStr for Family {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Family::ALL.into_iter().find(|f| f.as_str() == s).ok_or_else(|| format!("`{s}`: give dqn, ddqn or a2c"))
    }
}

impl Variant {
    /// A baseline: `algo` without stages.
    pub fn baseline(algo: Algo) -> Variant {
        Variant { algo, stages: StageKind::None, objective: None }
    }

    /// The file-name form of the paper's name: dqn, eid-g-dqn, ...
    pub fn slug(&self) -> String {
        self.to_string().to_lowercase().replace(['^', '_'], "-")
    }

    /// The family it belongs to (DQNPR is a DQN baseline).
    pub fn family(&self) -> Family {
        match self.algo {
            Algo::Dqn | Algo::Dqnpr => Family::Dqn,
            Algo::Ddqn => Family::Ddqn,
            Algo::A2c => Family::A2c,
        }
    }
}

impl std::fmt::Display for Variant {
    /// The paper's name.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let base = self.algo.paper_name();
        let obj = match self.objective {
            Some(Property::Goal) => "G",
            Some(Property::Return) | None => "R",
        };
        match self.stages {
            StageKind::None => f.write_str(base),
            StageKind::Eid => write!(f, "EID^{obj}_{base}"),
            StageKind::Epr => write!(f, "EPR^{obj}_{base}"),
        }
    }
}

impl std::str::FromStr for Variant {
    type Err = String;
    /// The paper's name: `DQN`, `DQNPR`, `EID^G_DQN`, `EPR^R_DDQN`, ...
    fn from_str(name: &str) -> Result<Self, String> {
        let err = || format!("unknown variant `{name}`; write DQN, DQNPR, DDQN, A2C or e.g. EID^G_DQN, EPR^R_DDQN");
        let algo = |s: &str| [Algo::Dqn, Algo::Dqnpr, Algo::Ddqn, Algo::A2c].into_iter().find(|a| a.paper_name() == s);
        if let Some(a) = algo(name) {
            return Ok(Variant::baseline(a));
        }
        let (stage, rest) = name.split_once('^').ok_or_else(err)?;
        let (obj, base) = rest.split_once('_').ok_or_else(err)?;
        let stages = match stage {
            "EID" => StageKind::Eid,
            "EPR" => StageKind::Epr,
            _ => return Err(err()),
        };
        let objective = match obj {
            "R" => Property::Return,
            "G" => Property::Goal,
            _ => return Err(err()),
        };
        Ok(Variant { algo: algo(base).ok_or_else(err)?, stages, objective: Some(objective) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_names_print_parse_and_slug() {
        let v: Variant = "EPR^G_DDQN".parse().unwrap();
        assert_eq!(v, Variant { algo: Algo::Ddqn, stages: StageKind::Epr, objective: Some(Property::Goal) });
        assert_eq!((v.to_string().as_str(), v.slug().as_str(), v.family()), ("EPR^G_DDQN", "epr-g-ddqn", Family::Ddqn));
        let pr: Variant = "DQNPR".parse().unwrap();
        assert_eq!((pr, pr.family(), pr.slug().as_str()), (Variant::baseline(Algo::Dqnpr), Family::Dqn, "dqnpr"));
        assert_eq!("EID^R_A2C".parse::<Variant>().unwrap().to_string(), "EID^R_A2C");
        for bad in ["EID^X_DQN", "EID^G_PPO", "EID_DQN", "dqn", "FOO^G_DQN", ""] {
            assert!(bad.parse::<Variant>().unwrap_err().contains("unknown variant"), "{bad}");
        }
        assert_eq!("ddqn".parse::<Family>().unwrap(), Family::Ddqn);
        assert!("ppo".parse::<Family>().is_err());
    }
}
