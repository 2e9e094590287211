//! `adr-mvs synth`.

use crate::error::{Result, SimError};

/// Arguments of `adr-mvs synth`.
#[derive(Debug, clap::Args)]
pub struct SynthArgs {}

/// Run `adr-mvs synth`.
pub fn run(_args: &SynthArgs) -> Result<()> {
    Err(SimError::Usage("`synth` is not implemented yet".into()))
}
