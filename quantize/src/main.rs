//! `quantize`: the twin's float export to kernel blobs, and blob inspection / checks.
//!
//! Exit codes: 0 ok; 1 an error (one line on stderr: I/O, a bad export or blob, a tensor
//! the writer rejects); 2 a usage error (clap); 3 `check` found a missing, extra, reshaped
//! or out-of-bound tensor, or a config mismatch.

use adr_mvs_kernel::blob::Blob;
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::aligned::AlignedBytes;
use adr_mvs_quantize::convert::{convert, dtype_name};
use adr_mvs_quantize::float::read_export;
use adr_mvs_quantize::report::{check, inspect};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "quantize",
    about = "ADR-MVS float export -> kernel weight blob",
    version
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum DTypeArg {
    F32,
    F16,
    Int8,
}

impl From<DTypeArg> for DType {
    fn from(d: DTypeArg) -> DType {
        match d {
            DTypeArg::F32 => DType::F32,
            DTypeArg::F16 => DType::F16,
            DTypeArg::Int8 => DType::I8,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Convert the twin's safetensors export to a blob (1-D tensors and biases stay f32).
    Convert {
        /// The float export (`python -m adrmvs.export`).
        #[arg(long = "in")]
        input: PathBuf,
        /// Storage dtype for weights.
        #[arg(long, value_enum)]
        dtype: DTypeArg,
        /// Blob to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// List a blob's config and tensors.
    Inspect {
        /// The blob.
        #[arg(long)]
        blob: PathBuf,
    },
    /// Compare a blob's dequantised tensors with the float export.
    Check {
        /// The float export.
        #[arg(long = "in")]
        input: PathBuf,
        /// The blob.
        #[arg(long)]
        blob: PathBuf,
    },
}

/// A failure: its one-line message and exit code.
struct Failure(String, u8);

fn read(path: &Path) -> Result<Vec<u8>, Failure> {
    std::fs::read(path).map_err(|e| Failure(format!("{}: {e}", path.display()), 1))
}

fn read_blob(path: &Path) -> Result<AlignedBytes, Failure> {
    Ok(AlignedBytes::new(&read(path)?))
}

fn parse<'a>(path: &Path, bytes: &'a AlignedBytes) -> Result<Blob<'a>, Failure> {
    Blob::parse(bytes.as_bytes()).map_err(|e| Failure(format!("{}: blob: {e}", path.display()), 1))
}

fn run(cli: Cli) -> Result<String, Failure> {
    match cli.command {
        Command::Convert { input, dtype, out } => {
            let model = read_export(&read(&input)?)
                .map_err(|e| Failure(format!("{}: {e}", input.display()), 1))?;
            let dtype = DType::from(dtype);
            let (bytes, summary) =
                convert(&model, dtype).map_err(|e| Failure(format!("convert: {e}"), 1))?;
            std::fs::write(&out, &bytes)
                .map_err(|e| Failure(format!("{}: {e}", out.display()), 1))?;
            Ok(format!(
                "wrote {} ({} requested; 1-D tensors and biases stay f32)\n{summary}",
                out.display(),
                dtype_name(dtype)
            ))
        }
        Command::Inspect { blob } => {
            let bytes = read_blob(&blob)?;
            Ok(inspect(&parse(&blob, &bytes)?))
        }
        Command::Check { input, blob } => {
            let model = read_export(&read(&input)?)
                .map_err(|e| Failure(format!("{}: {e}", input.display()), 1))?;
            let bytes = read_blob(&blob)?;
            let report = check(&model, &parse(&blob, &bytes)?);
            let text = report.render();
            if report.passed() {
                Ok(text)
            } else {
                println!("{text}");
                Err(Failure(
                    format!(
                        "check failed: {} tensor(s) not ok{}",
                        report.failures(),
                        if report.config_matches {
                            ""
                        } else {
                            ", config differs"
                        }
                    ),
                    3,
                ))
            }
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(text) => {
            println!("{text}");
            ExitCode::SUCCESS
        }
        Err(Failure(message, code)) => {
            eprintln!("error: {message}");
            ExitCode::from(code)
        }
    }
}
