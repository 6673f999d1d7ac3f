//! The quickstart: `cargo run --release -p ronet-train --bin quickstart`.
//!
//! 1. generates the synthetic VoD data of the config's `[synth]` table in its `data.root` if it is
//!    not there, or replaces it when its `synth.toml` is from another simulator version or other
//!    settings;
//! 2. trains the `small` model with `configs/quickstart.toml` (150 steps, bounded by steps) into `runs/quickstart`;
//! 3. evaluates its best checkpoint on the synthetic test split next to the zero-motion and
//!    constant-velocity predictors and ICP point-to-point, prints the table and writes the report
//!    and plots to `runs/quickstart/eval`.

use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context as _;
use burn::prelude::*;
use clap::Parser;
use ronet_data::output::print_stdout;
use ronet_data::synth::{META_FILE, generate, is_current};
use ronet_eval::baselines::{BaselineConfig, Method, odometer};
use ronet_eval::learned::Learned;
use ronet_eval::output::{results_markdown, write_outputs};
use ronet_eval::report::methods_json;
use ronet_eval::{Odometer, Protocol, evaluate};
use ronet_train::{Backend, TrainConfig, TrainOptions, train};

#[global_allocator]
static ALLOCATOR: ronet_model::alloc::Allocator = ronet_model::alloc::Allocator;

#[derive(Parser, Debug)]
#[command(
    name = "quickstart",
    version,
    about = "Synthetic data → train `small` with configs/quickstart.toml → evaluate against the baselines"
)]
struct Cli {
    /// The experiment config: its data root is generated if absent, then trained on.
    #[arg(long, default_value = "configs/quickstart.toml")]
    config: PathBuf,
    /// Where the run goes (a run already there is replaced: the quickstart starts fresh); `eval/` gets the
    /// results, trajectories and plots.
    #[arg(long, default_value = "runs/quickstart")]
    run_dir: PathBuf,
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let started = Instant::now();
    let config = TrainConfig::read(&cli.config)?;
    let root = &config.data.root;
    let Some(options) = &config.synth else {
        anyhow::bail!(
            "{}: the quickstart generates its data from the config's [synth] table, and this config has none",
            cli.config.display()
        );
    };
    if is_current(root, options) {
        eprintln!("[1/3] synthetic data: using {}", root.display());
    } else {
        // A tree from an older simulator (or other settings) is replaced: the results below are
        // only comparable to docs/measurements.md's on the data the current simulator writes.
        let replace = root.join(META_FILE).is_file();
        let verb = if replace {
            "regenerating (it is from another simulator version or other settings)"
        } else {
            "generating"
        };
        eprintln!("[1/3] synthetic data: {verb} {} ...", root.display());
        let report = generate(root, options, replace)
            .with_context(|| format!("generating {}", root.display()))?;
        eprintln!(
            "      wrote {} frames in {:.1} s",
            report.frames, report.seconds
        );
    }

    let t = &config.training;
    let bound = if t.max_minutes > 0.0 {
        format!(", at most {} min", t.max_minutes)
    } else {
        String::new()
    };
    eprintln!(
        "[2/3] training `{}` for {} epochs of at most {} steps{bound} into {} ...",
        config.model.preset,
        t.epochs,
        t.max_steps_per_epoch,
        cli.run_dir.display()
    );
    let options = TrainOptions {
        run_dir: cli.run_dir.clone(),
        backend: Backend::Flex,
        resume: false,
        overwrite: true,
        progress: std::io::stderr().is_terminal(),
        stop_after_steps: None,
    };
    let outcome = train(&config, &cli.config, &options)?;
    let ckpt = ronet_train::RunDir::new(&outcome.run_dir).best();

    eprintln!("[3/3] evaluating {} on the test split ...", ckpt.display());
    let (set, test) = config.data.load(&config.crop, config.data.test)?;
    let baselines = BaselineConfig::default().with_mean_step_of(&config.data.training(&set)?);
    let mut odometers: Vec<Box<dyn Odometer>> = vec![Box::new(Learned::load(
        &ckpt,
        &Device::flex(),
        &config.crop,
        config.validation.batch_pairs,
    )?)];
    for method in [
        Method::ZeroMotion,
        Method::ConstantVelocity,
        Method::IcpPo2po,
    ] {
        odometers.push(Box::new(odometer(method, &baselines)?));
    }
    let protocol = Protocol::preset(config.validation.protocol);
    let (rows, tracks) = evaluate(&mut odometers, &test, &config.crop, &protocol)?;
    let out = ronet_train::RunDir::new(&outcome.run_dir).eval();
    let json = methods_json(&rows);
    let files = write_outputs(&out, &rows, &tracks, &json)?;
    print_stdout(&results_markdown(&rows))?;
    print_stdout(&format!(
        "\nquickstart done in {:.1} min: {} files (report, trajectories, plots) in {}; plots: {}\n",
        started.elapsed().as_secs_f64() / 60.0,
        files.len(),
        out.display(),
        Path::new(&out).join("plots").display()
    ))?;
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
