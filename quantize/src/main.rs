//! `quantize`: the twin's float export to kernel blobs, and blob inspection / checks.
//!
//! Exit codes: 0 ok; 1 an error (one line on stderr: I/O, a bad export or blob, a tensor
//! the writer rejects, a dataset view that cannot be run); 2 a usage error (clap); 3 `check`
//! found a missing, extra, reshaped or out-of-bound tensor, or a config mismatch, or (with
//! `--data`) a depth change above `--max-mae-delta-cm` / `--max-p99-delta-cm`; `convert
//! --keep-auto` could not meet its budget even with every layer kept.

use adr_mvs_host_sim::dataset::{limit_from_env, read_bounded, Dataset, Sample};
use adr_mvs_host_sim::tiling::{
    default_threads, ModelBlob, Stitched, TileConfig, DEFAULT_MAX_BLOB_BYTES, MAX_BLOB_ENV,
};
use adr_mvs_kernel::blob::{Blob, MAGIC};
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::aligned::AlignedBytes;
use adr_mvs_quantize::convert::{convert, convert_with, dtype_name, Precision};
use adr_mvs_quantize::data_check::{run_check, LayerTiles};
use adr_mvs_quantize::float::{read_export, FloatModel};
use adr_mvs_quantize::report::{check, inspect};
use adr_mvs_quantize::sensitivity::{
    f32_reference, keep_auto, sensitivity, Sensitivity, SensitivityError,
};
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::fmt::Write as _;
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
        /// Keep this layer in `--keep-dtype` (repeatable): a tensor name or a prefix of
        /// one at a dot (`stage1.reg.conv2`, `fpn`); `quantize sensitivity` lists the layers.
        #[arg(long)]
        keep: Vec<String>,
        /// The dtype of kept layers.
        #[arg(long, value_enum, default_value = "f16")]
        keep_dtype: DTypeArg,
        /// Keep the most sensitive layers (measured on `--data`) until the blob's mean
        /// |depth change| against the f32 model is at most this many centimetres.
        #[arg(long, requires = "data")]
        keep_auto: Option<f64>,
        /// WHU-layout dataset for `--keep-auto`.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Write the `--keep-auto` sensitivity table and steps as JSON to this file.
        #[arg(long, requires = "keep_auto")]
        json: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Quantise each layer alone and measure what it does to the depth over a dataset,
    /// end to end (the ranking `convert --keep-auto` keeps layers by).
    Sensitivity {
        /// The float export.
        #[arg(long = "in")]
        input: PathBuf,
        /// The dtype each layer is quantised to.
        #[arg(long, value_enum, default_value = "int8")]
        dtype: DTypeArg,
        /// WHU-layout dataset.
        #[arg(long)]
        data: PathBuf,
        /// Write the table as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
    },
    /// List a blob's config and tensors.
    Inspect {
        /// The blob.
        #[arg(long)]
        blob: PathBuf,
    },
    /// Compare a blob's dequantised tensors with the float export and, with `--data`, the
    /// depth it gives against the reference's over a dataset, end to end.
    Check {
        /// The reference: the float export (safetensors; the weight comparison runs) or a
        /// reference blob (with `--data` only).
        #[arg(long = "in", visible_alias = "reference")]
        input: PathBuf,
        /// The blob to check.
        #[arg(long)]
        blob: PathBuf,
        /// WHU-layout dataset: run both models over its reference views as `adr-mvs run`
        /// does and compare depth and confidence per view (and against GT where it exists).
        #[arg(long)]
        data: Option<PathBuf>,
        /// Write the comparison as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Fail (exit 3) if the mean MAE against GT grows by more than this (centimetres).
        #[arg(long)]
        max_mae_delta_cm: Option<f64>,
        /// Fail (exit 3) if any view's 99th percentile of |depth delta| exceeds this (cm).
        #[arg(long)]
        max_p99_delta_cm: Option<f64>,
        /// Tiles per view in the per-layer activation table (default: every tile; 0 skips
        /// the table, which halves the run time).
        #[arg(long)]
        layer_tiles: Option<usize>,
        #[command(flatten)]
        run: RunArgs,
    },
}

/// How the dataset runs of `check --data`, `sensitivity` and `convert --keep-auto` go.
#[derive(Args)]
struct RunArgs {
    /// At most this many reference views (default: all).
    #[arg(long)]
    views: Option<usize>,
    /// Views per sample, reference included (as `adr-mvs run --views`).
    #[arg(long, default_value_t = 3)]
    sample_views: usize,
    /// Tile core side, half-resolution pixels (as `adr-mvs run`).
    #[arg(long, default_value_t = TileConfig::default().core)]
    tile_core: usize,
    /// Halo, half-resolution pixels.
    #[arg(long, default_value_t = TileConfig::default().halo)]
    halo: usize,
    /// Source windows may exceed the reference window by this many full-res pixels.
    #[arg(long, default_value_t = TileConfig::default().source_extra)]
    source_extra: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

impl RunArgs {
    fn tiles(&self) -> TileConfig {
        TileConfig {
            core: self.tile_core,
            halo: self.halo,
            overlap: self.halo / 2,
            source_extra: self.source_extra,
            ..TileConfig::default()
        }
    }

    fn threads(&self) -> usize {
        self.threads.unwrap_or_else(default_threads).max(1)
    }

    /// `data` opened with these options' views per sample.
    fn dataset(&self, data: &Path) -> Result<Dataset, Failure> {
        Dataset::open(data, self.sample_views).map_err(|e| Failure(e.to_string(), 1))
    }

    /// The samples of `data` these options select.
    fn samples(&self, data: &Path) -> Result<Vec<Sample>, Failure> {
        Ok(self
            .dataset(data)?
            .samples
            .into_iter()
            .take(self.views.unwrap_or(usize::MAX))
            .collect())
    }
}

/// The sensitivity table of `model` in `dtype` over `samples`, with the reference runs it
/// was measured against.
fn sensitivity_table(
    model: &FloatModel,
    dtype: DType,
    samples: &[Sample],
    run: &RunArgs,
) -> Result<(Sensitivity, Vec<Stitched>), Failure> {
    let (tiles, threads) = (run.tiles(), run.threads());
    let fail = |e: SensitivityError| Failure(e.to_string(), 1);
    eprintln!("the f32 reference over {} view(s)", samples.len());
    let refs = f32_reference(model, samples, &tiles, threads).map_err(fail)?;
    let table = sensitivity(
        model,
        dtype,
        samples,
        &refs,
        &tiles,
        threads,
        &mut |i, n, layer| eprintln!("[{i}/{n}] {layer} alone in {}", dtype_name(dtype)),
    )
    .map_err(fail)?;
    Ok((table, refs))
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), Failure> {
    let body = serde_json::to_string_pretty(value).map_err(|e| Failure(format!("json: {e}"), 1))?;
    std::fs::write(path, body + "\n").map_err(|e| Failure(format!("{}: {e}", path.display()), 1))
}

/// What `check --data` was asked for.
struct DataArgs {
    data: PathBuf,
    json: Option<PathBuf>,
    max_mae_delta_cm: Option<f64>,
    max_p99_delta_cm: Option<f64>,
    layer_tiles: LayerTiles,
    run: RunArgs,
}

/// A failure: its one-line message and exit code.
struct Failure(String, u8);

/// A model file (an export or a blob), read through `adr-mvs`'s bound on weight files (1 GiB,
/// `ADR_MVS_MAX_BLOB_BYTES`), so an endless or huge input is an error, not memory until the
/// process aborts.
fn read(path: &Path) -> Result<Vec<u8>, Failure> {
    let limit = limit_from_env(MAX_BLOB_ENV, DEFAULT_MAX_BLOB_BYTES);
    read_bounded(path, limit, MAX_BLOB_ENV, "a model file").map_err(|e| Failure(e.to_string(), 1))
}

fn read_blob(path: &Path) -> Result<AlignedBytes, Failure> {
    Ok(AlignedBytes::new(&read(path)?))
}

fn parse<'a>(path: &Path, bytes: &'a AlignedBytes) -> Result<Blob<'a>, Failure> {
    Blob::parse(bytes.as_bytes()).map_err(|e| Failure(format!("{}: blob: {e}", path.display()), 1))
}

fn run(cli: Cli) -> Result<String, Failure> {
    match cli.command {
        Command::Convert {
            input,
            dtype,
            out,
            keep,
            keep_dtype,
            keep_auto: budget,
            data,
            json,
            run,
        } => {
            let model = read_export(&read(&input)?)
                .map_err(|e| Failure(format!("{}: {e}", input.display()), 1))?;
            let dtype = DType::from(dtype);
            let keep_dtype = DType::from(keep_dtype);
            let known = model_layers(&model);
            if let Some(bad) = keep.iter().find(|k| !known.iter().any(|n| keeps(k, n))) {
                return Err(Failure(
                    format!("--keep {bad}: no tensor of {} is in it", input.display()),
                    1,
                ));
            }
            let mut precision = Precision {
                default: dtype,
                keep,
                keep_dtype,
            };
            let mut text = String::new();
            let mut over = None;
            if let (Some(budget), Some(data)) = (budget, data) {
                let samples = run.samples(&data)?;
                let (table, refs) = sensitivity_table(&model, dtype, &samples, &run)?;
                text.push_str(&table.render());
                let steps = keep_auto(
                    &model,
                    &table,
                    keep_dtype,
                    budget,
                    &samples,
                    &refs,
                    &run.tiles(),
                    run.threads(),
                    &mut |s| {
                        eprintln!(
                            "keeping {} layer(s): mean |delta| {:.4} cm, {} bytes",
                            s.keep.len(),
                            s.effect.mean_delta_cm,
                            s.bytes
                        )
                    },
                )
                .map_err(|e| Failure(e.to_string(), 1))?;
                let _ = writeln!(
                    text,
                    "\n--keep-auto {budget} cm: layers kept in {} one at a time, most sensitive first",
                    dtype_name(keep_dtype)
                );
                let _ = writeln!(
                    text,
                    "{:>5} {:<22} {:>12} {:>11} {:>11} {:>10}",
                    "kept", "last kept", "mean |d| cm", "p99 cm", "MAE d cm", "bytes"
                );
                for s in &steps {
                    let _ = writeln!(
                        text,
                        "{:>5} {:<22} {:>12.4} {:>11.3} {:>+11.4} {:>10}",
                        s.keep.len(),
                        s.keep.last().map_or("-", String::as_str),
                        s.effect.mean_delta_cm,
                        s.effect.worst_p99_cm,
                        s.effect.mae_delta_cm,
                        s.bytes
                    );
                }
                let chosen = steps.last().map(|s| s.keep.clone()).unwrap_or_default();
                if let Some(path) = &json {
                    let steps_json: Vec<serde_json::Value> = steps
                        .iter()
                        .map(|s| {
                            serde_json::json!({
                                "keep": s.keep,
                                "mean_abs_delta_cm": s.effect.mean_delta_cm,
                                "worst_p99_delta_cm": s.effect.worst_p99_cm,
                                "mae_delta_cm": s.effect.mae_delta_cm.is_finite().then_some(s.effect.mae_delta_cm),
                                "bytes": s.bytes,
                            })
                        })
                        .collect();
                    write_json(
                        path,
                        &serde_json::json!({
                            "budget_cm": budget,
                            "sensitivity": table.to_json(),
                            "steps": steps_json,
                        }),
                    )?;
                }
                if steps.last().is_none_or(|s| {
                    s.effect.mean_delta_cm.is_nan() || s.effect.mean_delta_cm > budget
                }) {
                    over = Some(format!(
                        "--keep-auto: the mean |depth change| stays above {budget} cm with every \
                         layer in {}",
                        dtype_name(keep_dtype)
                    ));
                }
                for k in chosen {
                    if !precision.keep.contains(&k) {
                        precision.keep.push(k);
                    }
                }
            }
            let (bytes, summary) = convert_with(&model, &precision)
                .map_err(|e| Failure(format!("convert: {e}"), 1))?;
            std::fs::write(&out, &bytes)
                .map_err(|e| Failure(format!("{}: {e}", out.display()), 1))?;
            let kept = if precision.keep.is_empty() {
                String::new()
            } else {
                format!(
                    "; kept in {}: {}",
                    dtype_name(keep_dtype),
                    precision.keep.join(", ")
                )
            };
            let _ = write!(
                text,
                "wrote {} ({} requested{kept}; 1-D tensors and biases stay f32)\n{summary}",
                out.display(),
                dtype_name(dtype)
            );
            match over {
                None => Ok(text),
                Some(why) => {
                    println!("{text}");
                    Err(Failure(why, 3))
                }
            }
        }
        Command::Sensitivity {
            input,
            dtype,
            data,
            json,
            run,
        } => {
            let model = read_export(&read(&input)?)
                .map_err(|e| Failure(format!("{}: {e}", input.display()), 1))?;
            let samples = run.samples(&data)?;
            let (table, _) = sensitivity_table(&model, DType::from(dtype), &samples, &run)?;
            if let Some(path) = &json {
                write_json(path, &table.to_json())?;
            }
            Ok(table.render())
        }
        Command::Inspect { blob } => {
            let bytes = read_blob(&blob)?;
            Ok(inspect(&parse(&blob, &bytes)?))
        }
        Command::Check {
            input,
            blob,
            data,
            json,
            max_mae_delta_cm,
            max_p99_delta_cm,
            layer_tiles,
            run,
        } => {
            let reference = read(&input)?;
            let is_blob = reference.get(..4) == Some(&MAGIC[..]);
            let mut text = String::new();
            let mut failed = None;
            // The weight comparison needs the float export; with a reference blob only the
            // data comparison runs.
            let reference_blob = if is_blob {
                if data.is_none() {
                    return Err(Failure(
                        format!(
                            "{}: a reference blob needs --data (the weight comparison reads a \
                             float export)",
                            input.display()
                        ),
                        1,
                    ));
                }
                Some(
                    ModelBlob::from_bytes(&reference, &input)
                        .map_err(|e| Failure(e.to_string(), 1))?,
                )
            } else {
                let model = read_export(&reference)
                    .map_err(|e| Failure(format!("{}: {e}", input.display()), 1))?;
                let bytes = read_blob(&blob)?;
                let report = check(&model, &parse(&blob, &bytes)?);
                text.push_str(&report.render());
                if !report.passed() {
                    failed = Some(format!(
                        "check failed: {} tensor(s) not ok{}",
                        report.failures(),
                        if report.config_matches {
                            ""
                        } else {
                            ", config differs"
                        }
                    ));
                }
                if data.is_none() {
                    None
                } else {
                    // The reference network for the data run: the export as an f32 blob.
                    let (f32_blob, _) = convert(&model, DType::F32)
                        .map_err(|e| Failure(format!("convert: {e}"), 1))?;
                    Some(
                        ModelBlob::from_bytes(&f32_blob, &input)
                            .map_err(|e| Failure(e.to_string(), 1))?,
                    )
                }
            };
            if let (Some(data), Some(reference_blob)) = (data, reference_blob) {
                let args = DataArgs {
                    data,
                    json,
                    max_mae_delta_cm,
                    max_p99_delta_cm,
                    run,
                    layer_tiles: match layer_tiles {
                        None => LayerTiles::All,
                        Some(0) => LayerTiles::Skip,
                        Some(n) => LayerTiles::AtMost(n),
                    },
                };
                let quantised = ModelBlob::read(&blob).map_err(|e| Failure(e.to_string(), 1))?;
                let (table, over) = data_check(&reference_blob, &quantised, &args)?;
                text.push_str(&table);
                // Both verdicts, when the weights and the data check fail.
                failed = match (failed, over) {
                    (Some(a), Some(b)) => Some(format!("{a}; {b}")),
                    (a, b) => a.or(b),
                };
            }
            match failed {
                None => Ok(text),
                Some(why) => {
                    println!("{text}");
                    Err(Failure(why, 3))
                }
            }
        }
    }
}

/// The tensor names of `model`.
fn model_layers(model: &FloatModel) -> Vec<String> {
    model.tensors.iter().map(|t| t.name.clone()).collect()
}

/// Whether `--keep k` covers tensor `name` (as [`Precision::keeps`]).
fn keeps(k: &str, name: &str) -> bool {
    Precision {
        default: DType::F32,
        keep: vec![k.to_string()],
        keep_dtype: DType::F32,
    }
    .keeps(name)
}

/// Runs the data comparison; returns its table and, if a gate was exceeded, why.
fn data_check(
    reference: &ModelBlob,
    quantised: &ModelBlob,
    args: &DataArgs,
) -> Result<(String, Option<String>), Failure> {
    let dataset = args.run.dataset(&args.data)?;
    let result = run_check(
        reference,
        quantised,
        &dataset,
        args.run.views,
        &args.run.tiles(),
        args.run.threads(),
        args.layer_tiles,
    )
    .map_err(|e| Failure(e.to_string(), 1))?;
    let mut text = format!(
        "\nend to end over {} view(s) of {} ({} against {}):\n",
        result.views.len(),
        args.data.display(),
        quantised.source.display(),
        reference.source.display()
    );
    text.push_str(&result.render());
    if let Some(path) = &args.json {
        let body = serde_json::to_string_pretty(&result.to_json())
            .map_err(|e| Failure(format!("json: {e}"), 1))?;
        std::fs::write(path, body + "\n")
            .map_err(|e| Failure(format!("{}: {e}", path.display()), 1))?;
    }
    let mut over = Vec::new();
    if let Some(limit) = args.max_mae_delta_cm {
        let d = result.mae_delta_cm();
        // A run without GT has no MAE: the gate cannot pass on nothing.
        if d.is_nan() || d > limit {
            over.push(format!("MAE change {d:+.3} cm exceeds {limit} cm"));
        }
    }
    if let Some(limit) = args.max_p99_delta_cm {
        let d = result.worst_p99_cm();
        if d.is_nan() || d > limit {
            over.push(format!("p99 |depth delta| {d:.3} cm exceeds {limit} cm"));
        }
    }
    Ok((text, (!over.is_empty()).then(|| over.join("; "))))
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
