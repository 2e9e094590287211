//! Subcommands of `adr-mvs`. Each module owns its arguments (`clap::Args`) and a `run`.

pub mod baseline;
pub mod demo;
pub mod eval;
pub mod plan;
pub mod run;
pub mod synth;
