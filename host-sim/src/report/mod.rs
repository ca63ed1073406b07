//! The report layer: the paper's tables as Markdown and CSV ([`tables`]), PNG plots
//! ([`plot`]) and the demo's `report.md` ([`demo`]).

pub mod demo;
pub mod plot;
pub mod tables;
