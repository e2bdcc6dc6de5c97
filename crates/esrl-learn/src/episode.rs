//! What one training episode produced, shared by all learners.

use esrl_env::Status;

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// Reached a goal.
    Goal,
    /// Crashed.
    Crash,
    /// Cut at the step limit T.
    Truncated,
}

impl EpisodeEnd {
    /// `goal`, `crash` or `truncated`.
    pub fn as_str(self) -> &'static str {
        match self {
            EpisodeEnd::Goal => "goal",
            EpisodeEnd::Crash => "crash",
            EpisodeEnd::Truncated => "truncated",
        }
    }

    /// From the last step's status.
    pub fn from_status(s: Status) -> Self {
        match s {
            Status::Goal => EpisodeEnd::Goal,
            Status::Crash => EpisodeEnd::Crash,
            Status::Running => EpisodeEnd::Truncated,
        }
    }

    /// Compact code (0 goal, 1 crash, 2 truncated).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Inverse of [`EpisodeEnd::code`].
    pub fn from_code(c: u8) -> Option<Self> {
        [EpisodeEnd::Goal, EpisodeEnd::Crash, EpisodeEnd::Truncated].get(c as usize).copied()
    }
}

/// Statistics of one episode, as the learner saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeStats {
    /// Steps taken.
    pub steps: u32,
    /// Undiscounted return.
    pub ret: f64,
    /// Discounted return.
    pub disc_ret: f64,
    /// How it ended.
    pub end: EpisodeEnd,
    /// Mean training loss over the episode's learning steps (NaN if none).
    pub mean_loss: f64,
}

/// Accumulates rewards and losses during an episode.
#[derive(Clone, Copy, Debug)]
pub struct EpisodeAcc {
    gamma: f64,
    disc: f64,
    steps: u32,
    ret: f64,
    disc_ret: f64,
    loss_sum: f64,
    loss_n: u64,
    end: EpisodeEnd,
}

impl EpisodeAcc {
    /// Starts an episode with discount `gamma`.
    pub fn new(gamma: f64) -> Self {
        EpisodeAcc {
            gamma,
            disc: 1.0,
            steps: 0,
            ret: 0.0,
            disc_ret: 0.0,
            loss_sum: 0.0,
            loss_n: 0,
            end: EpisodeEnd::Truncated,
        }
    }

    /// Records a step's reward and status.
    pub fn step(&mut self, reward: f32, status: Status) {
        self.steps += 1;
        self.ret += reward as f64;
        self.disc_ret += self.disc * reward as f64;
        self.disc *= self.gamma;
        self.end = EpisodeEnd::from_status(status);
    }

    /// Records a learning step's loss.
    pub fn loss(&mut self, l: f64) {
        self.loss_sum += l;
        self.loss_n += 1;
    }

    /// The finished statistics.
    pub fn finish(self) -> EpisodeStats {
        EpisodeStats {
            steps: self.steps,
            ret: self.ret,
            disc_ret: self.disc_ret,
            end: self.end,
            mean_loss: if self.loss_n == 0 { f64::NAN } else { self.loss_sum / self.loss_n as f64 },
        }
    }
}
