//! esrl's application layer: what the command line and the Python package both do, as
//! library calls that take typed values and report through an [`observe::Observer`] instead
//! of printing. It holds the run configuration's resolution ([`runconfig`]), the loader of
//! what a check is about ([`subject`]), the one check runner ([`check`]), comparisons of
//! runs ([`compare`]), the exact optimum ([`optimal`]), training a run
//! into its directory ([`train`]), sweeps and their local executor ([`sweep`]), what `reproduce` reads back from a run
//! ([`reproduce`]) and a baseline's learning curve from its policy snapshots ([`curve`]), the model as a JSON-lines service ([`model_service`]),
//! the benchmarks ([`bench`]), how long work learns that its user asked it to stop ([`interrupt`]) and how esrl starts
//! itself as a child process ([`process`]). It depends on no command-line or Python crate.

pub mod bench;
pub mod check;
pub mod compare;
pub mod curve;
pub mod interrupt;
pub mod model_service;
pub mod observe;
pub mod optimal;
pub mod process;
pub mod reproduce;
pub mod runconfig;
pub mod subject;
pub mod sweep;
pub mod train;
