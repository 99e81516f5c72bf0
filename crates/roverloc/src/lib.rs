//! `roverloc`: the pipeline that strings the stages together on a dataset, the scoring of each
//! stage against truth, the report, and the `roverloc` command line.
//!
//! The command line is a thin layer over [`cli`]; each command's logic lives in a function that
//! takes its input and output streams, so that it can be tested without a process.
//!
//! # Conventions
//!
//! Those of `mars-frames`: SI inside, degrees and hours only at the command-line boundary, with the
//! unit in every option and JSON field name. Architecture invariant: the pipeline reads `truth/`
//! only to score; no estimate ever reads it.

pub mod cli;
pub mod html;
pub mod pipeline;
pub mod report;
pub mod score;
pub mod stages;
