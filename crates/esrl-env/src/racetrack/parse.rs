//! The `.track` map format: `dim: H W`, then H rows of `x . s g i`.

use crate::grid::{Cell, GridLayout};
use std::fmt;

/// A malformed map file: where and what.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// The file name (or `<builtin:NAME>`).
    pub file: String,
    /// 1-based line number.
    pub line: usize,
    /// 1-based column number (0 when the whole line is at fault).
    pub column: usize,
    /// What is wrong and how to fix it.
    pub message: String,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.column > 0 {
            write!(f, "{}:{}:{}: {}", self.file, self.line, self.column, self.message)
        } else {
            write!(f, "{}:{}: {}", self.file, self.line, self.message)
        }
    }
}

impl std::error::Error for ParseError {}

/// Parses a `.track` file. `file` names the source in error messages.
pub fn parse_track(file: &str, text: &str) -> Result<GridLayout, ParseError> {
    let err =
        |line: usize, column: usize, message: String| ParseError { file: file.to_string(), line, column, message };
    let mut all: Vec<&str> = text.split('\n').map(|l| l.trim_end_matches('\r').trim_end_matches([' ', '\t'])).collect();
    while all.len() > 1 && all.last().is_some_and(|l| l.is_empty()) {
        all.pop();
    }
    let mut lines = all.into_iter();
    let first = lines.next().unwrap_or("");
    let mut words = first.split_whitespace();
    let head = words.next();
    match head {
        None => return Err(err(1, 0, "empty first line; expected `dim: HEIGHT WIDTH`".into())),
        // racetrackgym 0.2.3 ships maze with `d.m:`; its files read as they are.
        Some("dim:" | "d.m:") => {}
        Some(other) => {
            return Err(err(1, 1, format!("the first line starts with `{other}`; it must be `dim: HEIGHT WIDTH`")))
        }
    }
    let mut dims = [0usize; 2];
    for (k, what) in ["HEIGHT", "WIDTH"].iter().enumerate() {
        let w = words.next().ok_or_else(|| {
            err(1, first.len() + 1, format!("missing {what}; the first line must be `dim: HEIGHT WIDTH`"))
        })?;
        let col = first.find(w).unwrap_or(0) + 1;
        dims[k] = w
            .parse::<usize>()
            .ok()
            .filter(|&v| v > 0 && v <= 4096)
            .ok_or_else(|| err(1, col, format!("{what} `{w}` is not a whole number from 1 to 4096")))?;
    }
    if let Some(extra) = words.next() {
        let col = first.rfind(extra).unwrap_or(0) + 1;
        return Err(err(1, col, format!("unexpected `{extra}` after the dimensions")));
    }
    let (height, width) = (dims[0], dims[1]);
    let mut cells = Vec::with_capacity(height * width);
    let mut rows = 0;
    for (idx, line) in lines.enumerate() {
        let line_no = idx + 2;
        if rows == height {
            if !line.is_empty() {
                return Err(err(
                    line_no,
                    1,
                    format!("more than {height} map rows; fix HEIGHT in the `dim:` line or remove the extra rows"),
                ));
            }
            continue;
        }
        let mut n = 0;
        for (c, ch) in line.chars().enumerate() {
            if c >= width {
                return Err(err(
                    line_no,
                    c + 1,
                    format!("row is longer than WIDTH {width}; fix WIDTH in the `dim:` line or the row"),
                ));
            }
            cells.push(match ch {
                'x' => Cell::Wall,
                '.' => Cell::Free,
                's' => Cell::Start,
                'g' => Cell::Goal,
                'i' => Cell::Inner,
                other => {
                    return Err(err(
                        line_no,
                        c + 1,
                        format!("unknown cell character {other:?}; use x (wall), . (free), s (start), g (goal), i (drivable, not initial)"),
                    ))
                }
            });
            n += 1;
        }
        if n < width {
            return Err(err(
                line_no,
                n + 1,
                format!("row has {n} cells but WIDTH is {width}; pad the row or fix the `dim:` line"),
            ));
        }
        rows += 1;
    }
    if rows < height {
        return Err(err(
            rows + 2,
            0,
            format!("only {rows} map rows but HEIGHT is {height}; add rows or fix the `dim:` line"),
        ));
    }
    if !cells.contains(&Cell::Goal) {
        return Err(err(1, 0, "the map has no goal cell `g`; a Racetrack map needs a goal line".into()));
    }
    if !cells.iter().any(|c| matches!(c, Cell::Free | Cell::Start)) {
        return Err(err(1, 0, "the map has no free cell `.` or `s` to start from".into()));
    }
    Ok(GridLayout { height, width, cells })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(text: &str) -> (usize, usize, String) {
        let e = parse_track("t.track", text).unwrap_err();
        (e.line, e.column, e.message)
    }

    #[test]
    fn parses_with_crlf_trailing_spaces_and_missing_final_newline() {
        let g = parse_track("t", "dim: 2 3\r\n.sg  \r\nxi.").unwrap();
        assert_eq!((g.height, g.width), (2, 3));
        assert_eq!(g.cells, vec![Cell::Free, Cell::Start, Cell::Goal, Cell::Wall, Cell::Inner, Cell::Free]);
    }

    #[test]
    fn the_dimension_line_starts_with_dim_or_racetrackgyms_dm() {
        // racetrackgym 0.2.3 ships maze with "d.m:"; that spelling is accepted too.
        assert!(parse_track("t", "d.m: 1 2\n.g\n").is_ok());
        assert!(parse_track("t", "dim: 1 2\n.g\n").is_ok());
        for bad in ["dimension: 1 2\n.g\n", "dim 1 2\n.g\n", "size: 1 2\n.g\n"] {
            let (line, col, msg) = e(bad);
            assert_eq!((line, col), (1, 1), "{bad}");
            assert!(msg.contains("must be `dim: HEIGHT WIDTH`"), "{msg}");
        }
    }

    #[test]
    fn errors_name_line_and_column() {
        assert_eq!(e("dim: 2 3\n.sg\n.q.\n").0, 3);
        assert_eq!(e("dim: 2 3\n.sg\n.q.\n").1, 2);
        assert!(e("dim: 2 3\n.sg\n.q.\n").2.contains("unknown cell character 'q'"));
        let (l, c, m) = e("dim: 2 3\n.sg\n..\n");
        assert_eq!((l, c), (3, 3));
        assert!(m.contains("has 2 cells"));
        let (l, c, _) = e("dim: 2 3\n.sg\n....\n");
        assert_eq!((l, c), (3, 4));
        let (l, _, m) = e("dim: 3 3\n.sg\n...\n");
        assert_eq!(l, 4);
        assert!(m.contains("only 2 map rows"));
        let (l, _, m) = e("dim: 1 3\n.sg\n...\n");
        assert_eq!(l, 3);
        assert!(m.contains("more than 1"));
        let (l, c, m) = e("dim: two 3\n");
        assert_eq!((l, c), (1, 6));
        assert!(m.contains("HEIGHT"));
        assert!(e("dim: 3\n").2.contains("missing WIDTH"));
        assert!(e("").2.contains("empty first line"));
        assert!(e("dim: 1 3\n..x\n").2.contains("no goal"));
        assert!(e("dim: 1 3\nxgi\n").2.contains("no free cell"));
        assert!(e("dim: 0 3\n").2.contains("1 to 4096"));
    }
}
