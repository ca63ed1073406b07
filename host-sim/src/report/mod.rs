//! Reports: the paper's tables as Markdown and CSV, and PNG plots.

pub mod paper;
pub mod plot;
