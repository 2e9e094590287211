//! Subcommands of `adr-mvs`. Each module owns its arguments (`clap::Args`) and a `run`.

pub mod baseline;
pub mod eval;
pub mod synth;
