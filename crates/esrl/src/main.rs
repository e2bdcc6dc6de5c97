//! The `esrl` command: thin front end over the esrl crates. Flags are parsed and validated
//! here, then handed to library code; only this crate prints for people.

mod args;
mod commands;
mod interrupt;
mod runconfig;
mod subject;

use clap::{Parser, Subcommand};

/// esrl: train, verify and improve neural-network policies with deep statistical model
/// checking (DSMC) in the training loop.
#[derive(Parser, Debug)]
#[command(name = "esrl", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List the shipped Racetrack maps with size, initial cells and default noise.
    Maps(commands::maps::MapsArgs),
    /// Show a map.
    #[command(subcommand)]
    Map(commands::maps::MapCommand),
    /// Query an environment's model from any language through JSON lines on stdin.
    #[command(subcommand)]
    Env(commands::env::EnvCommand),
    /// Train a policy (DQN, DQNPR, dueling DQN or A2C) into a run directory.
    Train(commands::train::TrainArgs),
    /// Check a policy per start region: goal probability and return, with guarantees.
    Check(commands::check::CheckArgs),
    /// Draw pictures from saved results.
    #[command(subcommand)]
    Plot(commands::check::PlotCommand),
    /// Write a policy's induced Markov chain for Storm (DRN) and PRISM (explicit files).
    ExportChain(commands::check::ExportArgs),
    /// Compare runs: check each final policy and tabulate the paper's measures per variant.
    Compare(commands::compare::CompareArgs),
    /// Experiment grids: plan, run on all cores, submit to Slurm, follow, collect.
    #[command(subcommand)]
    Sweep(commands::sweep::SweepCommand),
    /// Measure esrl's hot paths on this machine.
    #[command(subcommand)]
    Bench(commands::bench::BenchCommand),
}

fn main() {
    // A closed pipe (`esrl maps | head`) ends the program quietly instead of with a panic.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info.payload().downcast_ref::<String>().map(String::as_str).unwrap_or("");
        if msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        default_hook(info);
    }));
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Maps(a) => commands::maps::list(a),
        Command::Map(c) => commands::maps::run(c),
        Command::Env(c) => commands::env::run(c),
        Command::Bench(c) => commands::bench::run(c),
        Command::Train(a) => commands::train::run(a),
        Command::Check(a) => commands::check::run(a),
        Command::Compare(a) => commands::compare::run(a),
        Command::Sweep(c) => commands::sweep::run(c),
        Command::Plot(c) => commands::check::plot(c),
        Command::ExportChain(a) => commands::check::export(a),
    };
    if let Err(e) = result {
        if let Some(exit) = e.downcast_ref::<interrupt::Exit>() {
            if !exit.message.is_empty() {
                eprintln!("{}", exit.message);
            }
            std::process::exit(exit.code);
        }
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
