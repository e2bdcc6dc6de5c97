//! Pictures, tables and files for people and other tools.
//!
//! Every picture is drawn twice from one description: as a PNG through a small RGB raster
//! ([`canvas::Canvas`], with an 8x8 bitmap font for text) and as an SVG document
//! ([`svg::Svg`]). Output files are written atomically ([`write_atomic`]): to a temporary file
//! beside the target, then renamed, so no reader ever sees half a file.

pub mod axis;
pub mod barchart;
pub mod cache;
pub mod canvas;
pub mod color;
pub mod compare;
pub mod curves;
mod draw;
pub mod mapview;
pub mod paired;
pub mod paper;
pub mod reproduce;
pub mod results;
pub mod stagefiles;
pub mod svg;
pub mod tensorboard;

pub use esrl_io::{rundir, write_atomic};
