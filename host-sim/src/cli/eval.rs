//! `adr-mvs eval`.

use crate::error::{Result, SimError};

/// Arguments of `adr-mvs eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {}

/// Run `adr-mvs eval`.
pub fn run(_args: &EvalArgs) -> Result<()> {
    Err(SimError::Usage("`eval` is not implemented yet".into()))
}
