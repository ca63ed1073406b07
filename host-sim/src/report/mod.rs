//! The report layer: the paper's tables as Markdown and CSV ([`tables`]), the paper's own
//! published tables beside ours ([`paper`]), PNG plots ([`plot`]) and the demo's
//! `report.md` ([`demo`]).

pub mod demo;
pub mod paper;
pub mod plot;
pub mod tables;
