//! The report layer: the paper's tables as Markdown and CSV ([`tables`]), the paper's own
//! published tables beside ours ([`paper`]), PNG plots ([`plot`]), the demo's
//! `report.md` ([`demo`]) and the relighting's example panels ([`relight`]).

pub mod demo;
pub mod paper;
pub mod plot;
pub mod relight;
pub mod tables;
