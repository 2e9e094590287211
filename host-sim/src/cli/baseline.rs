//! `adr-mvs baseline`.

use crate::error::{Result, SimError};

/// Arguments of `adr-mvs baseline`.
#[derive(Debug, clap::Args)]
pub struct BaselineArgs {}

/// Run `adr-mvs baseline`.
pub fn run(_args: &BaselineArgs) -> Result<()> {
    Err(SimError::Usage("`baseline` is not implemented yet".into()))
}
