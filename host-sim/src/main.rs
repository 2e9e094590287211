//! `adr-mvs`: the host simulator's command line.

use adr_mvs_host_sim::cli;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// ADR-MVS host simulator: drives the no_std kernel over whole datasets on a desktop.
#[derive(Debug, Parser)]
#[command(name = "adr-mvs", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the kernel's operators.
    Ops,
    /// Write synthetic aerial scenes in the WHU layout.
    Synth(cli::synth::SynthArgs),
    /// Score predicted depth maps against ground truth.
    Eval(cli::eval::EvalArgs),
    /// Run a baseline (scaled mono prior or plane sweep) over a dataset.
    Baseline(cli::baseline::BaselineArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Ops => {
            println!("adr-mvs kernel {} operators:", adr_mvs_kernel::VERSION);
            for op in adr_mvs_kernel::OPERATORS {
                println!("  {op}");
            }
            Ok(())
        }
        Command::Synth(a) => cli::synth::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Baseline(a) => cli::baseline::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("adr-mvs: {e}");
            ExitCode::FAILURE
        }
    }
}
