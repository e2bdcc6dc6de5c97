//! The crate graph ARCHITECTURE.md states, checked from every crate's Cargo.toml: the layers
//! point one way, the bottom crates stay small, and no library depends on a front end.

use std::collections::{BTreeMap, BTreeSet};

/// Every workspace crate's normal dependencies on other esrl crates.
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let crates = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let mut g = BTreeMap::new();
    for entry in std::fs::read_dir(crates).unwrap() {
        let manifest = entry.unwrap().path().join("Cargo.toml");
        let Ok(text) = std::fs::read_to_string(&manifest) else { continue };
        let t: toml::Table = text.parse().unwrap();
        let name = t["package"]["name"].as_str().unwrap().to_string();
        let deps = t
            .get("dependencies")
            .and_then(|d| d.as_table())
            .map(|d| d.keys().filter(|k| *k == "esrl" || k.starts_with("esrl-")).cloned().collect::<BTreeSet<_>>());
        g.insert(name, deps.unwrap_or_default());
    }
    g
}

/// Every esrl crate `c` depends on, directly or through others.
fn closure(g: &BTreeMap<String, BTreeSet<String>>, c: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![c.to_string()];
    while let Some(x) = todo.pop() {
        for d in g.get(&x).unwrap_or_else(|| panic!("no crate {x}")) {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

#[test]
fn the_layers_point_one_way() {
    let g = graph();
    let deps = |c: &str| g.get(c).unwrap_or_else(|| panic!("no crate {c}")).clone();
    let all = |c: &str| closure(&g, c);
    let set = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<BTreeSet<String>>();
    // The bottom: random streams and hashing, and file handling, depend on no esrl crate.
    assert_eq!(deps("esrl-rng"), set(&[]));
    assert_eq!(deps("esrl-io"), set(&[]));
    // Networks need only the random streams; environments those and file handling.
    assert_eq!(deps("esrl-nn"), set(&["esrl-rng"]));
    assert!(deps("esrl-env").is_subset(&set(&["esrl-rng", "esrl-io"])), "{:?}", deps("esrl-env"));
    // The checker never depends on the learners, nor they on it.
    assert!(!deps("esrl-check").contains("esrl-learn"));
    assert!(!deps("esrl-learn").contains("esrl-check"));
    // Files and pictures are made from values: neither the learners nor the stage loop, not
    // even through another crate.
    for below in ["esrl-learn", "esrl-stages"] {
        assert!(!all("esrl-report").contains(below), "esrl-report reaches {below}: {:?}", all("esrl-report"));
    }
    // Pictures are drawn from values and a map's grid: nothing above the environments.
    assert!(all("esrl-plot").is_subset(&set(&["esrl-env", "esrl-rng", "esrl-io"])), "{:?}", all("esrl-plot"));
    // Sweeps run esrl processes: file handling and hashing, none of the learning stack.
    assert_eq!(all("esrl-sweep"), set(&["esrl-io", "esrl-rng"]));
    // No library depends on a front end (the binary's crate or the Python module).
    for (c, d) in &g {
        if c != "esrl" && c != "esrl-py" {
            assert!(!d.contains("esrl") && !d.contains("esrl-py"), "{c} depends on a front end: {d:?}");
        }
    }
    assert!(!g.values().any(|d| d.contains("esrl-py")));
    // The application layer sits under both front ends: the Python module binds it.
    assert!(deps("esrl").contains("esrl-run") && deps("esrl-py").contains("esrl-run"));
}

#[test]
fn the_application_layer_knows_no_front_end_library() {
    // esrl-run is what the command line and Python share: it prints nothing, parses no flags
    // and knows nothing of Python, so neither clap, nor indicatif, nor pyo3 is among its
    // dependencies (nor a feature that pulls clap into the crates below it).
    let crates = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let t: toml::Table = std::fs::read_to_string(crates.join("esrl-run/Cargo.toml")).unwrap().parse().unwrap();
    let deps = t["dependencies"].as_table().unwrap();
    for front in ["clap", "indicatif", "pyo3", "numpy"] {
        assert!(!deps.contains_key(front), "esrl-run depends on {front}");
    }
    for (name, spec) in deps {
        let features = spec.get("features").and_then(|f| f.as_array()).cloned().unwrap_or_default();
        assert!(!features.iter().any(|f| f.as_str() == Some("clap")), "esrl-run turns on {name}'s clap feature");
    }
}
