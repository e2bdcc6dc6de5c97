//! `esrl maps` and `esrl map show`.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use esrl_env::racetrack::BUILTIN_MAPS;
use esrl_env::{with_env, AnyEnv, EnvKind, EnvSpec, Environment, Racetrack};
use esrl_plot::mapview::{map_text, MapPicture};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Arguments of `esrl maps`.
#[derive(Args, Debug)]
pub struct MapsArgs {
    /// Print the maps' attribution (sources and licences) instead.
    #[arg(long)]
    sources: bool,
}

/// `esrl map ...`
#[derive(Subcommand, Debug)]
pub enum MapCommand {
    /// Draw a map (or, with --env minigrid, a MiniGrid layout as in the paper's Fig. 4) in the
    /// terminal (# wall, . free, S start, G goal, i drivable non-initial, * selected) and
    /// optionally as PNG/SVG pictures.
    Show(ShowArgs),
}

/// Arguments of `esrl map show`.
#[derive(Args, Debug)]
pub struct ShowArgs {
    /// A shipped map name (see `esrl maps`) or the path of a .track file [default: maze;
    /// MiniGrid: zigzag].
    map: Option<String>,
    /// The environment whose map or layout to draw.
    #[arg(long, value_enum, default_value_t = EnvKind::Racetrack)]
    env: EnvKind,
    /// Mark the selected regions (dead ends with backtrack depth >= 2, or --overlay).
    #[arg(long)]
    selected: bool,
    /// Selected-region overlay file: the map's shape, `#` on selected cells.
    #[arg(long, value_name = "FILE")]
    overlay: Option<String>,
    /// Also write the picture as PNG.
    #[arg(long, value_name = "FILE")]
    png: Option<PathBuf>,
    /// Also write the picture as SVG.
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
}

/// `esrl maps`.
pub fn list(a: MapsArgs) -> Result<()> {
    if a.sources {
        print!("{}", esrl_env::racetrack::MAP_SOURCES);
        return Ok(());
    }
    println!("{:<22} {:>7} {:>9} {:>9} {:>6}  paper", "map", "size", "initial", "selected", "noise");
    for m in BUILTIN_MAPS {
        let t = Racetrack::load(m.name, None)?;
        let l = t.layout();
        let sel = t.selected().iter().filter(|&&s| s).count();
        println!(
            "{:<22} {:>7} {:>9} {:>9} {:>6}  {}",
            m.name,
            format!("{}x{}", l.height, l.width),
            t.n_regions(),
            sel,
            m.default_noise,
            if m.in_paper { "yes" } else { "" }
        );
    }
    println!("\nsize is rows x columns; `esrl maps --sources` gives origin and licence.");
    Ok(())
}

/// `esrl map ...`.
pub fn run(c: MapCommand) -> Result<()> {
    match c {
        MapCommand::Show(a) => show(a),
    }
}

/// Loads a map or layout, with an optional selected-region overlay file.
fn load_with_overlay(kind: EnvKind, map: &str, overlay: Option<&str>) -> Result<AnyEnv> {
    let mut env = EnvSpec { map: map.into(), ..EnvSpec::of(kind) }.load()?;
    if let Some(path) = overlay {
        let text = esrl_env::files::read_text_limited(Path::new(path), esrl_env::files::MAX_MAP_BYTES, "overlay file")
            .with_context(|| format!("cannot read selected-region overlay {path}"))?;
        env.set_selected_overlay(path, &text)?;
    }
    Ok(env)
}

/// Grids with more cells than this are not written as SVG (one element per cell).
const MAX_SVG_CELLS: usize = 1 << 20;

fn show(a: ShowArgs) -> Result<()> {
    let map = a.map.clone().unwrap_or_else(|| a.env.default_map().to_string());
    let env = load_with_overlay(a.env, &map, a.overlay.as_deref())?;
    let (name, detail) = env.describe();
    with_env!(&env, e => show_on(e, &a, &name, &detail))
}

fn show_on<E: Environment>(e: &E, a: &ShowArgs, name: &str, detail: &str) -> Result<()> {
    let l = e.layout();
    let cells = l.cells.len();
    if a.svg.is_some() && cells > MAX_SVG_CELLS {
        anyhow::bail!(
            "--svg: {name} has {cells} cells, too many for an SVG (at most {MAX_SVG_CELLS}, one element each); use --png"
        );
    }
    let mark = a.selected || a.overlay.is_some();
    let selected = mark.then(|| e.selected());
    let ansi = std::io::stdout().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let n_selected = e.selected().iter().filter(|&&s| s).count();
    println!(
        "{name} ({}x{}, {} initial cells{}, {detail})",
        l.height,
        l.width,
        e.n_regions(),
        if mark { format!(", {n_selected} selected") } else { String::new() },
    );
    println!("{}", map_text(l, e.region_cells(), selected, ansi).trim_end());
    let pic = MapPicture {
        layout: l,
        region_cells: e.region_cells(),
        selected,
        heat: None,
        title: vec![format!("{name} ({}x{})", l.height, l.width)],
    };
    if let Some(p) = &a.png {
        esrl_report::write_atomic(p, &pic.to_png())?;
        eprintln!("wrote {}", p.display());
    }
    if let Some(p) = &a.svg {
        esrl_report::write_atomic(p, pic.to_svg().as_bytes())?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}
