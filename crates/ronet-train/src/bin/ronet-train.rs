//! `ronet-train --config configs/X.toml [--set KEY=VALUE ...] [--run-dir DIR] [--backend flex|ndarray|wgpu] [--resume]`
//! and `ronet-train --config FILE --summary [--json]`.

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
    about = "Train CAO-RONet from an experiment config"
)]
struct Cli {
    /// The experiment config (configs/*.toml).
    #[arg(long)]
    config: PathBuf,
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
    /// Replace an existing run in --run-dir (a folder holding a run's config.toml).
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
    let config = TrainConfig::read_with(&cli.config, &cli.set)?;
    if cli.summary {
        let model = config.model_config(&cli.config)?.init(&Device::flex());
        let summary = Summary::of(&model);
        if cli.json {
            print_stdout(&format!(
                "{}\n",
                serde_json::to_string_pretty(&summary_json(&summary))?
            ))?;
        } else {
            print_stdout(&summary.to_string())?;
        }
        return Ok(());
    }
    let run_dir = cli.run_dir.clone().unwrap_or_else(|| {
        let stem = cli
            .config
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
    let outcome = train(&config, &cli.config, &options)?;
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
