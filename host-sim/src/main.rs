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
    /// Run the network (a weight blob) over a dataset, tile by tile in a fixed arena.
    Run(cli::run::RunArgs),
    /// Synthesise a small scene and run the built-in model on it (no downloads).
    Demo(cli::demo::DemoArgs),
    /// Print a tile's arena plan region by region.
    Plan(cli::plan::PlanArgs),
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
        Command::Run(a) => cli::run::run(a),
        Command::Demo(a) => cli::demo::run(a),
        Command::Plan(a) => cli::plan::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("adr-mvs: {e}");
            ExitCode::FAILURE
        }
    }
}
