//! `ronet-train --config configs/X.toml [--set KEY=VALUE ...] [--run-dir DIR] [--backend flex|ndarray|wgpu]
//! [--init-from CKPT] [--resume]`, `ronet-train --config FILE --summary [--json]` and
//! `ronet-train curves RUN [RUN ...] --out STEM`.

use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::process::ExitCode;

use burn::prelude::*;
use clap::Parser;
use ronet_data::output::print_stdout;
use ronet_model::Summary;
use ronet_train::{Backend, TrainConfig, TrainOptions, train};

#[global_allocator]
static ALLOCATOR: ronet_model::alloc::Allocator = ronet_model::alloc::Allocator;

#[derive(Parser, Debug)]
#[command(
    name = "ronet-train",
    version,
    about = "Train CAO-RONet from an experiment config",
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// The experiment config (configs/*.toml).
    #[arg(long, required = true)]
    config: Option<PathBuf>,
    /// Start from this checkpoint's weights (e.g. models/ronet-small-synth/model.bpk) with a fresh
    /// optimizer and schedule; the same as `--set training.init_from=CKPT`. Its network must be the
    /// run's; its input scaling is kept. `--set training.init_pairs_seen=N` starts the curves at N.
    #[arg(long, value_name = "CKPT", conflicts_with = "resume")]
    init_from: Option<PathBuf>,
    /// Change one key of the config, e.g. `--set optimizer.schedule=cosine` or
    /// `--set model.overrides.norm=group` (repeatable; the value in TOML syntax, a bare word is a
    /// string). The run's config.toml records the result; --resume needs the same changes.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Run directory (default: runs/<config file stem>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "flex")]
    backend: Backend,
    /// Continue the run in --run-dir from its last checkpoint.
    #[arg(long, conflicts_with = "overwrite")]
    resume: bool,
    /// Replace the run in --run-dir: removes what ronet-train wrote there; a folder that is not a
    /// run directory, or one holding files of anyone else's, is refused with them named.
    #[arg(long)]
    overwrite: bool,
    /// Print the model summary (parameters per module, GFLOP per frame pair) and exit.
    #[arg(long)]
    summary: bool,
    /// With --summary: one JSON document.
    #[arg(long, requires = "summary")]
    json: bool,
    /// Testing aid: stop after N steps as if the process had been killed there.
    #[arg(long, hide = true)]
    stop_after_steps: Option<usize>,
}

#[derive(clap::Subcommand, Debug)]
enum Command {
    /// Overlay the learning curves of runs (their metrics.csv and levels.csv) into STEM.svg and
    /// STEM.png.
    Curves {
        /// Run directories.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Output path without extension: writes STEM.svg and STEM.png.
        #[arg(long)]
        out: PathBuf,
        /// Replace STEM.svg / STEM.png when they exist.
        #[arg(long)]
        force: bool,
    },
}

fn curves(runs: &[PathBuf], out: &std::path::Path, force: bool) -> anyhow::Result<()> {
    let targets = [out.with_extension("svg"), out.with_extension("png")];
    if !force && let Some(existing) = targets.iter().find(|p| p.exists()) {
        anyhow::bail!(
            "{} exists; choose another --out or pass --force to replace it",
            existing.display()
        );
    }
    let read: Vec<_> = runs
        .iter()
        .map(|dir| ronet_train::curves::read_run(dir))
        .collect::<Result<_, _>>()?;
    for path in ronet_train::curves::write(out, &read)? {
        print_stdout(&format!("wrote {}\n", path.display()))?;
    }
    Ok(())
}

fn summary_json(summary: &Summary) -> serde_json::Value {
    serde_json::json!({
        "preset": summary.preset,
        "parameters": summary.parameters(),
        "gflop_per_pair": summary.nominal_flops() / 1e9,
        "executed_gflop_per_pair": summary.executed_flops() / 1e9,
        "modules": summary.rows.iter().map(|r| serde_json::json!({
            "module": r.module,
            "parameters": r.parameters,
            "gflop_per_pair": r.nominal_flops / 1e9,
            "executed_gflop_per_pair": r.executed_flops / 1e9,
        })).collect::<Vec<_>>(),
    })
}

fn run(cli: Cli) -> anyhow::Result<()> {
    if let Some(Command::Curves { runs, out, force }) = &cli.command {
        return curves(runs, out, *force);
    }
    let config_path = cli.config.clone().expect("clap requires --config");
    let mut set = cli.set.clone();
    if let Some(ckpt) = &cli.init_from {
        let text = toml::Value::String(ckpt.display().to_string()).to_string();
        set.push(format!("training.init_from={text}"));
    }
    let config = TrainConfig::read_with(&config_path, &set)?;
    if cli.summary {
        let model = config.model_config(&config_path)?.init(&Device::flex());
        let summary = Summary::of(&model);
        let t = &config.training;
        if cli.json {
            let mut json = summary_json(&summary);
            json["training"] = serde_json::json!({
                "loop": t.training_loop,
                "batch_clips": t.batch_clips,
                "clip_len": t.clip_len,
                "optimizer_steps_per_batch": config.optimizer_steps_per_batch(),
            });
            print_stdout(&format!("{}\n", serde_json::to_string_pretty(&json)?))?;
        } else {
            print_stdout(&summary.to_string())?;
            print_stdout(&format!("\ntraining: {}\n", t.training_loop.describe(t)))?;
        }
        return Ok(());
    }
    let run_dir = cli.run_dir.clone().unwrap_or_else(|| {
        let stem = config_path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        PathBuf::from("runs").join(stem)
    });
    let options = TrainOptions {
        run_dir,
        backend: cli.backend,
        resume: cli.resume,
        overwrite: cli.overwrite,
        progress: std::io::stderr().is_terminal(),
        stop_after_steps: cli.stop_after_steps,
    };
    let outcome = train(&config, &config_path, &options)?;
    if let Some(best) = &outcome.state.best {
        print_stdout(&format!(
            "best checkpoint: {} (epoch {}, validation t_rel {:.4} m/m, r_rel {:.4} deg/m)\n",
            ronet_train::RunDir::new(&outcome.run_dir).best().display(),
            best.epoch,
            best.t_rel,
            best.r_rel
        ))?;
    }
    Ok(())
}

fn main() -> ExitCode {
    ronet_model::backend::setup_threads();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
