//! `rpx-build`: compile RGB-D recordings into a skill index.
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "rpx-build", version, about = "Compile first-person RGB-D recordings into a content-addressed skill index")]
struct Cli {
    /// The skill index directory (objects/, refs/, meta.redb).
    #[arg(long, global = true, default_value = "index", env = "RPX_INDEX")]
    index: PathBuf,
    #[command(subcommand)]
    command: Command,
}

/// Which dataset through which pipeline.
#[derive(clap::Args)]
struct Target {
    /// Dataset definition (recordings, camera, licence).
    #[arg(long, default_value = "datasets/sample.toml")]
    dataset: PathBuf,
    /// Pipeline definition (stages, parameters, model pins).
    #[arg(long, default_value = "pipelines/light.toml")]
    pipeline: PathBuf,
    /// Use your own model file for a role, e.g. `--model hand_landmarks=my.onnx` (repeatable);
    /// its BLAKE3 is what the index records.
    #[arg(long = "model", value_name = "ROLE=PATH")]
    models: Vec<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Build the index: run every stage instance whose output does not exist yet (in parallel),
    /// then write the clip table and the dataset's root manifest. Exit 1 if a recording failed
    /// (the others are still built), 3 if a stage is not implemented yet, 130 if interrupted.
    Build {
        #[command(flatten)]
        target: Target,
        /// Parallel stage instances (default: number of CPUs).
        #[arg(short = 'j', long)]
        jobs: Option<usize>,
        /// Hide the progress bars.
        #[arg(long)]
        no_progress: bool,
    },
    /// What is built, stale (and which input, parameter or model changed) or missing.
    Status {
        #[command(flatten)]
        target: Target,
    },
    /// The provenance chain of an artifact: an object id (or a unique prefix) or
    /// DATASET/RECORDING/STAGE[#CLIP].
    Explain { artifact: String },
    /// Re-hash every object and check every root's tree; exit 1 on any problem.
    Verify {
        /// Delete corrupt objects so that the next build recreates them.
        #[arg(long)]
        delete_corrupt: bool,
    },
    /// Remove objects that no root refers to.
    Gc {
        /// Only report what would be removed.
        #[arg(long)]
        dry_run: bool,
    },
    /// List the clips of the index with their captions and lengths.
    Ls {
        /// Dataset name (needed when the index holds several).
        #[arg(long)]
        dataset: Option<String>,
    },
    /// Show what a recording holds: duration, frames, fps, resolutions, intrinsics, topics, sync.
    Inspect {
        /// The MCAP recording.
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Turn a folder of colour/depth images and intrinsics.json into an MCAP recording.
    ImportFrames(ImportFramesArgs),
}

#[derive(clap::Args)]
struct ImportFramesArgs {
    /// Folder with color/ (PNG/JPG), depth/ (16-bit PNG) and intrinsics.json.
    dir: PathBuf,
    /// Output recording.
    #[arg(short, long)]
    output: PathBuf,
    /// Frame rate, for frame-numbered file names (000123.png).
    #[arg(long)]
    fps: Option<f64>,
    /// Chunk compression: zstd, lz4 or none.
    #[arg(long, default_value = "zstd")]
    compression: String,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let index = cli.index.clone();
    use rpx_compiler::commands;
    let code = match cli.command {
        Command::Build { target, jobs, no_progress } => {
            // Ctrl-C: stop starting instances, keep what is built, exit 130.
            let _ = ctrlc::set_handler(|| rpx_compiler::build::INTERRUPTED.store(true, std::sync::atomic::Ordering::SeqCst));
            let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
            commands::build(&index, &target.pipeline, &target.dataset, &target.models, jobs, !no_progress)?
        }
        Command::Status { target } => commands::status(&index, &target.pipeline, &target.dataset, &target.models)?,
        Command::Explain { artifact } => commands::explain(&index, &artifact)?,
        Command::Verify { delete_corrupt } => commands::verify(&index, delete_corrupt)?,
        Command::Gc { dry_run } => commands::gc(&index, dry_run)?,
        Command::Ls { dataset } => commands::ls(&index, dataset.as_deref())?,
        Command::Inspect { file, json } => {
            inspect(&file, json)?;
            0
        }
        Command::ImportFrames(args) => {
            import_frames(args)?;
            0
        }
    };
    std::process::exit(code)
}

/// `rpx-build inspect FILE.mcap [--json]`
fn inspect(file: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let report = rpx_core::recording::inspect(file)?;
    if json {
        println!("{}", report.to_json());
    } else {
        print!("{report}");
    }
    Ok(())
}

/// `rpx-build import-frames DIR -o out.mcap`, with a progress bar.
fn import_frames(args: ImportFramesArgs) -> anyhow::Result<()> {
    use rpx_core::recording::{ChunkCompression, ImportOptions, WriterOptions};
    let compression = match args.compression.as_str() {
        "zstd" => ChunkCompression::Zstd,
        "lz4" => ChunkCompression::Lz4,
        "none" => ChunkCompression::None,
        other => anyhow::bail!("--compression {other:?}: expected zstd, lz4 or none"),
    };
    let opts = ImportOptions {
        dir: args.dir,
        output: args.output.clone(),
        fps: args.fps,
        writer: WriterOptions { compression, ..WriterOptions::default() },
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} images {elapsed_precise} eta {eta}")
            .map_err(|e| anyhow::anyhow!("progress style: {e}"))?,
    );
    let summary = rpx_core::recording::import_frames(&opts, &mut |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    });
    bar.finish_and_clear();
    let summary = summary?;
    println!(
        "wrote {}: {} colour and {} depth images, {:.3} s",
        args.output.display(),
        summary.color_images,
        summary.depth_images,
        (summary.last_timestamp_ns - summary.first_timestamp_ns) as f64 * 1e-9
    );
    Ok(())
}
