//! The `esrl` command as a library: the command line (parsed with clap, validated, handed to
//! the esrl crates) callable in-process, by the `esrl` binary and by the Python package
//! (`esrl.cli`, `esrl.train`). Only this crate prints for people.

pub mod args;
pub mod commands;
pub mod terminal;

pub use esrl_run::process::{self_command, self_command_words, set_self_command};
pub use esrl_run::{interrupt, runconfig, subject};

use clap::{Parser, Subcommand};

/// esrl: train, verify and improve neural-network policies with deep statistical model
/// checking (DSMC) in the training loop.
#[derive(Parser, Debug)]
#[command(name = "esrl", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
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
    /// The best any policy can do per start region (finite environments): value iteration
    /// on the full MDP, written as results.json/CSV/heat maps, and the MDP for Storm.
    Optimal(commands::optimal::OptimalArgs),
    /// Compare runs: check each final policy and tabulate the paper's measures per variant.
    Compare(commands::compare::CompareArgs),
    /// Experiment grids: plan, run on all cores, submit to Slurm, follow, collect.
    #[command(subcommand)]
    Sweep(commands::sweep::SweepCommand),
    /// Reproduce the paper: its experiment grid as sweeps, the final policies checked, and a
    /// report of Figs. 5–21 with a verdict per claim.
    Reproduce(commands::reproduce::ReproduceArgs),
    /// Measure esrl's hot paths on this machine.
    #[command(subcommand)]
    Bench(commands::bench::BenchCommand),
}

/// A command that did not succeed: its exit status and what it says (empty when it said
/// it already, as `--help` does).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// Exit status.
    pub code: i32,
    /// The message, as the command line prints it.
    pub message: String,
}

thread_local! {
    /// The command lines being run on this thread, outermost first (`reproduce` runs others).
    static COMMANDS: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The outermost esrl command line this thread runs, as given (`esrl reproduce ...`; inside
/// Python too, where the process's own arguments are the interpreter's).
pub fn command_line() -> String {
    COMMANDS.with(|c| c.borrow().first().cloned()).unwrap_or_else(|| std::env::args().collect::<Vec<_>>().join(" "))
}

/// Runs the command line `argv` (program name first) in this process and returns how it
/// failed, without printing the failure (the Python package raises it as an exception).
pub fn try_run<I, T>(argv: I) -> Result<(), Failure>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let argv: Vec<std::ffi::OsString> = argv.into_iter().map(Into::into).collect();
    COMMANDS.with(|c| c.borrow_mut().push(argv.iter().map(|a| a.to_string_lossy()).collect::<Vec<_>>().join(" ")));
    let result = dispatch(argv);
    COMMANDS.with(|c| c.borrow_mut().pop());
    result
}

fn dispatch(argv: Vec<std::ffi::OsString>) -> Result<(), Failure> {
    let cli = match Cli::try_parse_from(argv) {
        Ok(c) => c,
        Err(e) => {
            let code = e.exit_code();
            if code == 0 {
                // --help and --version print and succeed.
                let _ = e.print();
                return Ok(());
            }
            return Err(Failure { code, message: e.render().to_string() });
        }
    };
    if let Err(e) = esrl_nn::check_isa_request() {
        return Err(Failure { code: 2, message: format!("error: {e}") });
    }
    let result = match cli.command {
        Command::Maps(a) => commands::maps::list(a),
        Command::Map(c) => commands::maps::run(c),
        Command::Env(c) => commands::env::run(c),
        Command::Bench(c) => commands::bench::run(c),
        Command::Train(a) => commands::train::run(a),
        Command::Check(a) => commands::check::run(a),
        Command::Compare(a) => commands::compare::run(a),
        Command::Sweep(c) => commands::sweep::run(c),
        Command::Reproduce(a) => commands::reproduce::run(a),
        Command::Plot(c) => commands::check::plot(c),
        Command::ExportChain(a) => commands::check::export(a),
        Command::Optimal(a) => commands::optimal::run(a),
    };
    result.map_err(|e| match e.downcast_ref::<interrupt::Exit>() {
        Some(exit) => Failure { code: exit.code, message: exit.message.clone() },
        None => Failure { code: 1, message: format!("error: {e:#}") },
    })
}

/// Runs the command line `argv` (program name first) in this process; prints a failure and
/// returns the exit status. Nothing exits the process.
pub fn run<I, T>(argv: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    match try_run(argv) {
        Ok(()) => 0,
        Err(f) => {
            if !f.message.is_empty() {
                eprintln!("{}", f.message.trim_end());
            }
            f.code
        }
    }
}
