//! Results, statistics and reports for people and other tools: check results and their
//! files, the files of a run's stages, comparisons and their paired statistics, the paper's
//! claims and the `reproduce` report, TensorBoard event files. The pictures themselves are
//! drawn by `esrl-plot`. Output files are written atomically ([`write_atomic`]): to a
//! temporary file beside the target, then renamed, so no reader ever sees half a file.

pub mod cache;
pub mod compare;
pub mod paired;
pub mod paper;
pub mod reproduce;
pub mod results;
pub mod stagefiles;
pub mod tensorboard;

pub use esrl_io::{rundir, write_atomic};
