//! `esrl reproduce` end to end on a tiny budget: the Maze part of the grid for the DQN
//! family, two seeds, every figure of that part written, a verdict per claim, and a second
//! call that trains nothing.

use std::path::Path;

mod common;
use common::esrl_status as esrl;

#[test]
fn a_tiny_reproduce_writes_every_figure_and_a_verdict_per_claim() {
    let out = std::env::temp_dir().join(format!("esrl-reproduce-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = out.to_str().unwrap();
    let (code, text) = esrl(&["reproduce", "--report-only", "--only", "maze", "--families", "dqn", "--out", o]);
    assert!(code == 1 && text.contains("no finished run"), "{text}");
    let quick = [
        "reproduce",
        "--only",
        "maze",
        "--families",
        "dqn",
        "--seeds",
        "2",
        "--scale",
        "0.005",
        "--set",
        "stages.eps=0.3",
        "--set",
        "stages.count=2",
        "--out",
        o,
    ];
    let (code, text) = esrl(&quick);
    assert_eq!(code, 0, "{text}");
    let report = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    for n in 5..=21 {
        assert!(report.contains(&format!("## Fig. {n}:")), "Fig. {n} missing");
    }
    assert!(report.contains("12 runs found"), "{report}");
    assert!(report.contains("`stages.eps=0.3`, `stages.count=2`"));
    // The Maze DQN-family figures: the heat-map panels of Fig. 5 (four variants on one
    // scale, three paired differences on another), bars of Figs. 6 and 16, as PNG and SVG.
    let dir = out.join("report");
    for stem in [
        "fig05-maze-return",
        "fig05-maze-return-minus-dqn",
        "fig06-maze-return_variance",
        "fig06-maze-return_mean",
        "fig16-maze-goal_mean",
        "fig16-maze-goal_mean_selected",
    ] {
        for ext in ["png", "svg"] {
            let f = dir.join(format!("{stem}.{ext}"));
            assert!(f.metadata().map(|m| m.len() > 100).unwrap_or(false), "{} missing", f.display());
        }
    }
    // Every tested comparison of the paper's figures has a verdict of the rule's words.
    let verdicts = ["supports", "contradicts", "inconclusive", "missing"];
    let rows: Vec<&str> = report
        .lines()
        .filter(|l| (l.starts_with("| EID^") || l.starts_with("| EPR^")) && (l.contains(" > ") || l.contains(" < ")))
        .collect();
    assert!(rows.len() >= 10, "{report}");
    assert!(rows.iter().all(|r| verdicts.iter().any(|v| r.trim_end().ends_with(&format!("{v} |")))), "{rows:?}");
    assert!(report.contains("## Learning curves") && report.contains("EID^R_DQN on maze"));
    // A baseline's curve: its snapshots at the stage points (P = 50 and P + L = 100 here),
    // checked as a stage checks. Up to P a variant trains what its base algorithm trains, so
    // DQN's first point and EID^G_DQN's first stage evaluate one policy: two estimates of one
    // mean E (606 regions, 21 runs each at ε = 0.3) that must agree closely.
    let runs = out.join("sweeps/racetrack-0/runs");
    let curve = std::fs::read_to_string(runs.join("maze-dqn-seed1/baseline-curve.csv")).unwrap();
    let rows: Vec<Vec<&str>> = curve.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.iter().map(|r| r[0]).collect::<Vec<_>>(), ["50", "100"], "{curve}");
    let stage = std::fs::read_to_string(runs.join("maze-eid-g-dqn-seed1/stages/summary.csv")).unwrap();
    let first: Vec<&str> = stage.lines().nth(1).unwrap().split(',').collect();
    let (baseline, staged): (f64, f64) = (rows[0][3].parse().unwrap(), first[3].parse().unwrap());
    assert_eq!(first[1], "50");
    assert!((baseline - staged).abs() < 0.05, "DQN's snapshot {baseline} against EID^G's stage {staged}");
    assert!(report.contains("**DQN on maze** (2 seeds, no stages)"), "{report}");
    // What the rule says and what came after the first results: a two-sided test whose
    // verdict checks the sign, Holm per figure and over the report, Welch beside it, the
    // DQNPR disclosure, the claims of the text with the optimum on Maze.
    for words in [
        "**two-sided**",
        "report-wide",
        "Welch",
        "**The families grow",
        "DQNPR uses importance-sampling weights",
        "diverged",
        "## Claims of the text",
        "most DQN seeds ≥ 0.9",
    ] {
        assert!(report.contains(words), "{words} missing");
    }
    assert!(!report.contains("share their first P episodes)"), "the old sharing claim is gone");
    let near = report.lines().find(|l| l.starts_with("| most DQN seeds ≥ 0.9 | maze")).unwrap();
    assert!(near.contains(" of ") && near.contains(" seeds"), "{near}");
    // The same report as one self-contained page, pictures embedded.
    let html = std::fs::read_to_string(out.join("report/report.html")).unwrap();
    assert!(html.contains("<h2 id=\"fig-5\">") && html.matches("data:image/png;base64,").count() >= 7);
    assert!(dir.join("curves-maze-r.png").exists() && dir.join("curves-maze-g.svg").exists());
    // Again: nothing is trained, the report is the same but for its command line.
    let mtime = |p: &Path| p.metadata().unwrap().modified().unwrap();
    let policy = out.join("sweeps/racetrack-0/runs/maze-dqn-seed1/policy.safetensors");
    let before = mtime(&policy);
    let (code, text) = esrl(&quick);
    assert_eq!(code, 0, "{text}");
    assert_eq!(mtime(&policy), before);
    assert!(text.contains("12 done before, 0 to run"), "{text}");
    // The same flags in another order and another spelling of the directory are the same
    // reproduce; so is the directory moved elsewhere.
    let name = out.file_name().unwrap().to_str().unwrap();
    let respelled = format!("{}/./sub/../{name}", out.parent().unwrap().display());
    let mut swapped: Vec<&str> = quick.iter().map(|a| if *a == o { respelled.as_str() } else { a }).collect();
    let (i, j) = (
        swapped.iter().position(|a| *a == "stages.eps=0.3").unwrap(),
        swapped.iter().position(|a| *a == "stages.count=2").unwrap(),
    );
    swapped.swap(i, j);
    swapped.insert(1, "--report-only");
    // A damaged curve file is a cache: the run stays in the report and its curve is
    // computed again from the snapshots.
    let curve_file = runs.join("maze-dqn-seed1/baseline-curve.csv");
    std::fs::write(&curve_file, "episode,garbage\n").unwrap();
    let (code, text) = esrl(&swapped);
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("computed again") && !text.contains("left out of the report"), "{text}");
    assert_eq!(std::fs::read_to_string(&curve_file).unwrap(), curve);
    let again = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(again.contains("12 runs found"));
    let moved = out.with_file_name(format!("{name}-moved"));
    let _ = std::fs::remove_dir_all(&moved);
    std::fs::rename(&out, &moved).unwrap();
    let m = moved.to_str().unwrap();
    let mut at_moved: Vec<&str> = quick.iter().map(|a| if *a == o { m } else { a }).collect();
    at_moved.insert(1, "--report-only");
    // A run whose results no longer fit its map is checked again, not a crash; so is one
    // whose values no check can give (a goal probability of 2).
    let results = moved.join("sweeps/racetrack-0/runs/maze-dqn-seed2/check/results.json");
    let json = std::fs::read_to_string(&results).unwrap();
    let regions = |t: &str| serde_json::from_str::<serde_json::Value>(t).unwrap()["regions"].clone();
    let cut = json.find("\"regions\"").unwrap();
    std::fs::write(&results, format!("{}\"regions\": []}}", &json[..cut])).unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("checking the run again") && text.contains("maze-dqn-seed2"), "{text}");
    let report = std::fs::read_to_string(moved.join("report/report.md")).unwrap();
    assert!(report.contains("12 runs found"), "{report}");
    assert_eq!(regions(&std::fs::read_to_string(&results).unwrap()), regions(&json));
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["regions"][0]["goal"]["value"] = 2.0.into();
    std::fs::write(&results, v.to_string()).unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("goal estimate 2") && text.contains("checking the run again"), "{text}");
    assert_eq!(regions(&std::fs::read_to_string(&results).unwrap()), regions(&json));
    // A run that cannot be read at all is left out and named.
    let config = moved.join("sweeps/racetrack-0/runs/maze-dqn-seed2/config.toml");
    let config_text = std::fs::read(&config).unwrap();
    std::fs::write(&config, "[train\n").unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("left out of the report") && text.contains("maze-dqn-seed2"), "{text}");
    let report = std::fs::read_to_string(moved.join("report/report.md")).unwrap();
    assert!(report.contains("11 runs found") && report.contains("**Left out:** 1 finished runs"), "{report}");
    std::fs::write(&config, config_text).unwrap();
    // Results copied from another seed's run name another policy's hash: the run is checked
    // again, and its own results come back (once they counted seed 1 twice).
    let runs = moved.join("sweeps/racetrack-0/runs");
    std::fs::copy(runs.join("maze-dqn-seed1/check/results.json"), &results).unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("made for another policy"), "{text}");
    assert_eq!(regions(&std::fs::read_to_string(&results).unwrap()), regions(&json));
    std::fs::write(&results, &json).unwrap();
    // Damaged training files leave their run out, named (their cells once read as NaN or 0).
    let staged = runs.join("maze-eid-g-dqn-seed2");
    for (file, garbage) in [
        (
            runs.join("maze-dqn-seed2/intensity.csv"),
            "row,col,cell,episodes_started,states_used_for_learning\n1,2,free,NaN,0\n",
        ),
        (runs.join("maze-dqn-seed2/intensity.csv"), "row,col,cell,episodes_started,states_used_for_learning\n"),
        (staged.join("stages/summary.csv"), "stage,episode,seconds,mean_E,mean_E_selected\n1,x,0.1,0.5,0.5\n"),
        (staged.join("stages/summary.csv"), "stage,episode,seconds,mean_E,mean_E_selected\n"),
    ] {
        let good = std::fs::read(&file).unwrap();
        std::fs::write(&file, garbage).unwrap();
        let (code, text) = esrl(&at_moved);
        let name = file.parent().unwrap().to_str().unwrap().split('/').rev().find(|p| p.starts_with("maze-")).unwrap();
        assert!(code == 0 && text.contains("left out of the report") && text.contains(name), "{garbage}: {text}");
        std::fs::write(&file, good).unwrap();
    }
    // A second hostile pass: runs relabelled by their config.toml, or holding another run's
    // policy, were counted under the wrong variant or seed; results of a looser check, or of
    // another T, replaced the exact final check. Each is now left out, named, or checked again.
    let (dqn, dqnpr) = (runs.join("maze-dqn-seed1/config.toml"), runs.join("maze-dqnpr-seed1/config.toml"));
    let (a, b) = (std::fs::read(&dqn).unwrap(), std::fs::read(&dqnpr).unwrap());
    std::fs::write(&dqn, &b).unwrap();
    std::fs::write(&dqnpr, &a).unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("maze-dqn-seed1: ") && text.contains("maze-dqnpr-seed1: "), "{text}");
    assert!(text.contains("trained with other settings"), "{text}");
    std::fs::write(&dqnpr, &b).unwrap();
    std::fs::write(&dqn, String::from_utf8(a.clone()).unwrap().replace("\nseed = 1\n", "\nseed = 2\n")).unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("maze-dqn-seed1: ") && text.contains("(seed"), "{text}");
    std::fs::write(&dqn, &a).unwrap();
    let own = runs.join("maze-eid-g-dqn-seed2/policy.safetensors");
    let kept = std::fs::read(&own).unwrap();
    std::fs::copy(runs.join("maze-dqnpr-seed2/policy.safetensors"), &own).unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("is not this run's policy") && text.contains("variant = DQNPR"), "{text}");
    std::fs::write(&own, kept).unwrap();
    // A policy of the same variant, seed and length trained with other settings: its metadata
    // agrees, but it is not the run's last snapshot.
    let other = out.with_file_name(format!("{name}-other"));
    let (code, text) = esrl(&[
        "train",
        "--map",
        "maze",
        "--seed",
        "1",
        "--episodes",
        "150",
        "--set",
        "dqn.batch=64",
        "--set",
        "dqn.learn_start=64",
        "--quiet",
        "--out",
        other.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{text}");
    let dqn_policy = runs.join("maze-dqn-seed1/policy.safetensors");
    let kept = std::fs::read(&dqn_policy).unwrap();
    std::fs::copy(other.join("policy.safetensors"), &dqn_policy).unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("differs from its last snapshot"), "{text}");
    std::fs::write(&dqn_policy, kept).unwrap();
    let _ = std::fs::remove_dir_all(&other);
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["task"]["horizon"] = 50.into();
    std::fs::write(&results, v.to_string()).unwrap();
    let (code, text) = esrl(&at_moved);
    assert!(code == 0 && text.contains("T = 50") && text.contains("checking the run again"), "{text}");
    assert_eq!(regions(&std::fs::read_to_string(&results).unwrap()), regions(&json));
    let seed2 = runs.join("maze-dqn-seed2");
    let (code, text) = esrl(&[
        "check",
        seed2.to_str().unwrap(),
        "--method",
        "okamoto",
        "--eps",
        "0.45",
        "--eps-return",
        "45",
        "--quiet",
    ]);
    assert_eq!(code, 0, "{text}");
    let (code, text) = esrl(&at_moved);
    assert!(
        code == 0 && text.contains("not the paper's final check") && text.contains("checking the run again"),
        "{text}"
    );
    assert_eq!(regions(&std::fs::read_to_string(&results).unwrap()), regions(&json));
    std::fs::write(&results, json).unwrap();
    std::fs::rename(&moved, &out).unwrap();
    // Other flags on the same directory are refused, before anything changes, for training
    // and for the report alike; a bad setting leaves no sweep file behind.
    let sweep_file = out.join("sweeps/racetrack-0.toml");
    let text_before = std::fs::read_to_string(&sweep_file).unwrap();
    let mut other = quick.to_vec();
    let at = other.iter().position(|a| *a == "stages.eps=0.3").unwrap();
    other[at] = "stages.eps=0.2";
    let (code, text) = esrl(&other);
    assert!(code == 1 && text.contains("was made with other flags"), "{text}");
    let (code, text) = esrl(&["reproduce", "--report-only", "--out", o]);
    assert!(code == 1 && text.contains("was made with other flags"), "{text}");
    assert_eq!(std::fs::read_to_string(&sweep_file).unwrap(), text_before);
    let fresh = out.join("fresh");
    let f = fresh.to_str().unwrap();
    let (code, text) =
        esrl(&["reproduce", "--only", "maze", "--families", "dqn", "--set", "stages.eps=-1", "--out", f]);
    assert!(code == 1 && text.contains("stages.eps"), "{text}");
    assert!(!fresh.join("sweeps/racetrack-0.toml").exists());
    // Too many jobs are refused once, before any sweep file is written; a --set with a line
    // break in it is refused (its second line was dropped without a word).
    let (code, text) = esrl(&["reproduce", "--only", "maze", "--families", "dqn", "--jobs", "100000", "--out", f]);
    assert!(code == 1 && text.matches("--jobs 100000").count() == 1, "{text}");
    assert!(!fresh.join("sweeps/racetrack-0.toml").exists());
    let (code, text) = esrl(&[
        "reproduce",
        "--only",
        "maze",
        "--families",
        "dqn",
        "--set",
        "stages.eps=0.3\nstages.count=1",
        "--out",
        f,
    ]);
    assert!(code == 1 && text.contains("one line"), "{text}");
    assert!(!fresh.join("sweeps/racetrack-0.toml").exists());
    // A sweep file that is not text is not one esrl wrote: refused, and left as it is.
    std::fs::write(&sweep_file, b"\xff\xfe").unwrap();
    let (code, text) = esrl(&quick);
    assert!(code == 1 && text.contains("was made with other flags"), "{text}");
    assert_eq!(std::fs::read(&sweep_file).unwrap(), b"\xff\xfe");
    let _ = std::fs::remove_dir_all(&out);
}
