//! esrl's pictures: map pictures and heat maps ([`mapview`]), bar charts ([`barchart`]) and
//! learning curves ([`curves`]), with their axes ([`axis`]) and colours ([`color`]).
//!
//! Every picture is drawn twice from one description: as a PNG through a small RGB raster
//! ([`canvas::Canvas`], with an 8x8 bitmap font for text) and as an SVG document
//! ([`svg::Svg`]). The crate makes pictures from values only: it knows the grid of an
//! environment and nothing of learners, checks or files.

pub mod axis;
pub mod barchart;
pub mod canvas;
pub mod color;
pub mod curves;
mod draw;
pub mod mapview;
pub mod svg;
