//! One module per subcommand group.

pub mod bench;
pub mod check;
pub mod compare;
pub mod env;
pub mod maps;
pub mod optimal;
pub mod reproduce;
pub mod sweep;
pub mod train;
