//! The Racetrack maps shipped inside the binary (see `maps/SOURCES.md` for origin and licence).

/// A shipped map: name, file text, the paper's (or our) default noise.
#[derive(Clone, Copy, Debug)]
pub struct BuiltinMap {
    /// Name used on the command line, e.g. `maze`.
    pub name: &'static str,
    /// The `.track` text.
    pub text: &'static str,
    /// Default probability that an action fails.
    pub default_noise: f64,
    /// Whether the paper uses this map (barto-big, maze, river-deadend).
    pub in_paper: bool,
}

macro_rules! map {
    ($name:literal, $noise:expr, $paper:expr) => {
        BuiltinMap {
            name: $name,
            text: include_str!(concat!("../../maps/", $name, ".track")),
            default_noise: $noise,
            in_paper: $paper,
        }
    };
}

/// Every shipped map. Noise: the paper's for its three maps (barto-big 0.5, maze 0.1,
/// river-deadend 0.5); 0.5 for the other river maps (as the authors' follow-up work runs
/// them); 0.1 elsewhere.
pub const BUILTIN_MAPS: &[BuiltinMap] = &[
    map!("barto-big", 0.5, true),
    map!("maze", 0.1, true),
    map!("river-deadend", 0.5, true),
    map!("barto-small", 0.1, false),
    map!("tiny", 0.1, false),
    map!("ring", 0.1, false),
    map!("river", 0.5, false),
    map!("river-narrow", 0.5, false),
    map!("river-deadend-narrow", 0.5, false),
    map!("hansen-bigger", 0.1, false),
    map!("maze-small", 0.1, false),
    map!("maze-extended", 0.1, false),
    map!("maze-and-shortcuts", 0.1, false),
    map!("shortcut-big", 0.1, false),
    map!("double-track", 0.1, false),
    map!("large-curves", 0.1, false),
    map!("ring-4", 0.1, false),
    map!("empty-40x40", 0.1, false),
    map!("empty-80x80", 0.1, false),
];

/// The attribution file shipped with the maps.
pub const MAP_SOURCES: &str = include_str!("../../maps/SOURCES.md");

/// Looks a shipped map up by name.
pub fn builtin_map(name: &str) -> Option<&'static BuiltinMap> {
    BUILTIN_MAPS.iter().find(|m| m.name == name)
}
