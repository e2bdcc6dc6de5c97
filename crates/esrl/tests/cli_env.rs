//! The `esrl` binary end to end: map listing, map pictures, the JSON-lines model service.

use std::io::Write;
use std::process::{Command, Stdio};

fn esrl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_esrl"))
}

fn pipe(args: &[&str], input: &str) -> (String, String, bool) {
    let mut child =
        esrl().args(args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    (String::from_utf8(out.stdout).unwrap(), String::from_utf8(out.stderr).unwrap(), out.status.success())
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("esrl-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn transitions_answer_each_line_and_report_bad_queries_in_place() {
    // maze: (27,29) is a start cell in the bottom-right corner; noise 0.1.
    // Action 3 = (ax,ay) = (-1,0): v' = (-1,0), the car moves up to (26,29).
    // The failed action keeps v = 0: standstill, -5.
    let input = "{\"state\":[27,29,0,0],\"action\":3}\n\n{\"state\":[0,0,0,0],\"action\":4}\nnot json\n{\"state\":[27,29,0,0],\"action\":9}\n{\"state\":[27,29,0,1],\"action\":4}\n";
    let (out, _, ok) = pipe(&["env", "transitions", "--map", "maze"], input);
    assert!(ok);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 5, "{out}");
    assert_eq!(
        lines[0],
        r#"{"outcomes":[{"p":0.9,"state":[26,29,-1,0],"reward":0,"status":"running"},{"p":0.1,"state":[27,29,0,0],"reward":-5,"status":"running"}]}"#
    );
    assert!(lines[1].starts_with(r#"{"error":"line 3: position (0, 0) is a goal cell"#), "{}", lines[1]);
    assert!(lines[2].starts_with(r#"{"error":"line 4: "#));
    assert!(lines[3].contains("action 9 is not an index"));
    // Velocity (0,1) at the right edge: off the grid at column 30, both outcomes crash there.
    assert_eq!(lines[4], r#"{"outcomes":[{"p":1,"state":[27,30,0,1],"reward":-50,"status":"crash"}]}"#);
    for l in &lines {
        serde_json::from_str::<serde_json::Value>(l).unwrap();
    }
}

#[test]
fn noise_override_and_observe() {
    let (out, _, ok) =
        pipe(&["env", "transitions", "--map", "tiny", "--noise", "0"], "{\"state\":[2,0,0,0],\"action\":7}\n");
    assert!(ok);
    assert_eq!(out.trim(), r#"{"outcomes":[{"p":1,"state":[2,1,0,1],"reward":0,"status":"running"}]}"#);
    let (out, _, ok) = pipe(&["env", "observe", "--map", "tiny"], "{\"state\":[2,0,1,-1]}\n");
    assert!(ok);
    assert_eq!(out.trim(), r#"{"obs":[2,0,1,-1,1,1,1,3,3,3,2,3,0,3,3]}"#);
    let (_, err, ok) = pipe(&["env", "transitions", "--map", "tiny", "--noise", "1.5"], "");
    assert!(!ok);
    assert!(err.contains("noise 1.5 is not a probability"), "{err}");
}

#[test]
fn malformed_user_map_names_file_line_and_column() {
    let d = temp_dir("badmap");
    let p = d.join("bad.track");
    std::fs::write(&p, "dim: 2 3\n.sg\n.q.\n").unwrap();
    let out = esrl().args(["map", "show", p.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains(&format!("{}:3:2: unknown cell character 'q'", p.display())), "{err}");
    let out = esrl().args(["map", "show", "no-such-map"]).output().unwrap();
    assert!(String::from_utf8(out.stderr).unwrap().contains("esrl maps"));
}

#[test]
fn map_show_writes_png_and_svg() {
    let d = temp_dir("show");
    let (png, svg) = (d.join("m.png"), d.join("m.svg"));
    let out = esrl()
        .args(["map", "show", "maze", "--selected", "--png", png.to_str().unwrap(), "--svg", svg.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("141 selected"));
    // 29 map rows after the header line.
    assert_eq!(text.lines().count(), 30);
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
}

#[test]
fn maps_lists_every_shipped_map() {
    let out = esrl().arg("maps").output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    for name in ["barto-big", "maze", "river-deadend", "tiny", "large-curves"] {
        assert!(text.contains(name));
    }
    assert!(text.lines().any(|l| l.starts_with("maze ") && l.contains("606") && l.contains("0.1")));
}
