//! `ronet-model summary --preset paper`: parameters per module and FLOPs per frame pair;
//! `ronet-model config --preset small`: a preset's complete config TOML;
//! `ronet-model import --pytorch weights.pth --out DIR`: the authors' weights as a ronet checkpoint;
//! `ronet-model forward --ckpt DIR --inputs IN --out OUT`: one frame pair from `.npy` files;
//! `ronet-model parity --fixture DIR`: the imported fixture weights against the authors' outputs;
//! `ronet-model train-step --ckpt DIR --inputs IN --out OUT [--clip]`: the authors' training step.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use burn::prelude::*;
use clap::{Parser, Subcommand};
use ronet_data::Field;
use ronet_data::output::print_stdout;
use ronet_model::config::Compat;
use ronet_model::npy;
use ronet_model::{Backend, ModelConfig, PairBatch, Summary, checkpoint, import, parity};

#[global_allocator]
static ALLOCATOR: ronet_model::alloc::Allocator = ronet_model::alloc::Allocator;

#[derive(Parser)]
#[command(version, about = "CAO-RONet model tools")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print parameters per module and estimated FLOPs per frame pair.
    Summary {
        /// Preset: paper, small or tiny.
        #[arg(long, default_value = "paper", conflicts_with = "config")]
        preset: String,
        /// A model config TOML (e.g. a checkpoint's model.toml) instead of a preset.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Print a preset's complete model config as TOML (a starting point for a custom model).
    Config {
        #[arg(long, default_value = "paper")]
        preset: String,
    },
    /// Convert the authors' PyTorch weights (NEU-REAL/CAO-RONet `CAO_RONet.state_dict()`, a .pth)
    /// into a ronet checkpoint DIR/model.bpk + DIR/model.toml (`compat = "authors-code"`).
    Import {
        /// The `torch.save(net.state_dict())` file.
        #[arg(long)]
        pytorch: PathBuf,
        /// Output directory (created; an existing model.bpk in it is not replaced).
        #[arg(long)]
        out: PathBuf,
    },
    /// Run one frame pair given as .npy files and write the outputs as float32 .npy.
    ///
    /// IN holds pc1.npy, pc2.npy (1, 3, N) and ft1.npy, ft2.npy (1, F, N), channel-first as the
    /// authors pass them (F = the model's features: [v_r, RCS, RCS] for an imported model). OUT
    /// gets rotation.npy (1, 4; w x y z) and translation.npy (1, 3): T = frame 2 from frame 1; with
    /// compat = "authors-code" also odm_q.npy and odm_t.npy, the authors' forward's first two outputs.
    Forward {
        /// A checkpoint directory (with model.bpk) or its model.bpk.
        #[arg(long)]
        ckpt: PathBuf,
        #[arg(long)]
        inputs: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t)]
        backend: Backend,
    },
    /// Run the authors' training on a checkpoint of their network (from `import --pytorch`) and
    /// write what it computes under their tensor names and layouts (float32 .npy).
    ///
    /// Pair mode: IN holds pc1.npy, pc2.npy, ft1.npy, ft2.npy (1, 3, 256) and gt_trans.npy
    /// (1, 4, 4; frame 2 from frame 1); one step of their loop (train-mode BatchNorm, their loss,
    /// Adam lr 1e-3 with weight decay 1e-4 added to the gradient). OUT gets loss.npy, loss_q.npy,
    /// loss_x.npy, grads/<name>.npy and after/<name>.npy (the parameters after the step).
    /// With --clip: IN holds frames_pc.npy, frames_ft.npy (6, 3, 256) and gt_trans.npy (5, 4, 4);
    /// their five steps over the clip, the history detached between them, from a fresh optimizer.
    /// OUT gets steps.json and after/.
    TrainStep {
        /// A checkpoint directory (with model.bpk) or its model.bpk.
        #[arg(long)]
        ckpt: PathBuf,
        #[arg(long)]
        inputs: PathBuf,
        /// Output directory (created; refused when it holds anything).
        #[arg(long)]
        out: PathBuf,
        /// The 5-pair clip loop instead of one pair step.
        #[arg(long)]
        clip: bool,
        #[arg(long, value_enum, default_value_t)]
        backend: Backend,
    },
    /// Import the parity fixture's weights and compare every submodule and output with the
    /// authors' (exit status 1 when one differs by more than --tolerance of its largest value).
    Parity {
        /// The fixture directory (weights.pth, inputs, activations; see docs/authors-code.md).
        #[arg(long)]
        fixture: PathBuf,
        #[arg(long, value_enum, default_value_t)]
        backend: Backend,
        #[arg(long, default_value_t = 1e-4)]
        tolerance: f32,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Summary { preset, config } => {
            let config = match config {
                Some(path) => checkpoint::read_config_file(&path)?,
                None => ModelConfig::preset(&preset)?,
            };
            let model = config.init(&Device::flex());
            print_stdout(&Summary::of(&model).to_string())?;
        }
        Command::Config { preset } => print_stdout(&ModelConfig::preset(&preset)?.to_toml())?,
        Command::Import { pytorch, out } => {
            let trainee = import::import_pytorch(&pytorch, &Device::flex())?;
            let weights = out.join(checkpoint::WEIGHTS_FILE);
            // An import never replaces a file: neither a checkpoint nor a model.toml of anyone's.
            for file in [
                weights.clone(),
                checkpoint::config_path(&weights),
                checkpoint::loss_weights_path(&weights),
            ] {
                if std::fs::symlink_metadata(&file).is_ok() {
                    anyhow::bail!(
                        "{} exists; not replacing it (choose another --out)",
                        file.display()
                    );
                }
            }
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            // The loss weights go beside the network: `train-step` and a warm start read them.
            checkpoint::save_trainee(&trainee, &weights)?;
            print_stdout(&format!(
                "wrote {} and {} ({} parameters; the loss weights in {})\n",
                weights.display(),
                checkpoint::config_path(&weights).display(),
                ronet_model::summary::count_trainable(&trainee.network),
                checkpoint::loss_weights_path(&weights).display()
            ))?;
        }
        Command::Forward {
            ckpt,
            inputs,
            out,
            backend,
        } => forward(&ckpt, &inputs, &out, backend)?,
        Command::TrainStep {
            ckpt,
            inputs,
            out,
            clip,
            backend,
        } => {
            let device = backend.device()?.without_autodiff();
            let report = ronet_model::train_step::run(&ckpt, &inputs, &out, clip, &device)?;
            for (j, s) in report.steps.iter().enumerate() {
                print_stdout(&format!(
                    "step {j}: loss {:.7} (loss_q {:.7}, loss_x {:.7})\n",
                    s.total, s.rotation, s.translation
                ))?;
            }
            print_stdout(&format!(
                "wrote {} files under {}\n",
                report.files,
                out.display()
            ))?;
        }
        Command::Parity {
            fixture,
            backend,
            tolerance,
        } => {
            let device = backend.device()?.without_autodiff();
            let fixture = parity::Fixture::open(&fixture)?;
            let model = parity::import_fixture(&fixture, &device)?;
            let comparisons = parity::compare(&model, &fixture, &device)?;
            print_stdout(&parity::table(&comparisons))?;
            let effects = parity::quirk_effects(&model, &fixture, &device)?;
            print_stdout("\nEach behaviour of the authors' code switched back to ronet's:\n\n")?;
            print_stdout(&parity::effects_table(&effects))?;
            let failed: Vec<&str> = comparisons
                .iter()
                .filter(|c| !c.within(tolerance))
                .map(|c| c.name.as_str())
                .collect();
            if !failed.is_empty() {
                anyhow::bail!(
                    "{} of {} outputs differ by more than {tolerance:e} of their largest value: {}",
                    failed.len(),
                    comparisons.len(),
                    failed.join("; ")
                );
            }
            print_stdout(&format!(
                "all {} outputs within {tolerance:e} of their largest value\n",
                comparisons.len()
            ))?;
        }
    }
    Ok(())
}

fn forward(ckpt: &Path, inputs: &Path, out: &Path, backend: Backend) -> anyhow::Result<()> {
    let device = backend.device()?.without_autodiff();
    let model = checkpoint::load(&checkpoint::weights_path(ckpt), &device)?;
    let config = model.config().clone();
    let n = config.num_points;
    let read = |name: &str, fields: &[Field]| {
        npy::read_channels_first(&inputs.join(name), 1, fields, n, &device)
    };
    let xyz = [Field::X, Field::Y, Field::Z];
    let batch = PairBatch {
        source_xyz: read("pc1.npy", &xyz)?,
        target_xyz: read("pc2.npy", &xyz)?,
        source_features: read("ft1.npy", &config.features)?,
        target_features: read("ft2.npy", &config.features)?,
        source_valid: Tensor::ones([1, n], &device),
    };
    let output = model.forward_clips(&batch, 1);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut files = vec![
        ("rotation.npy", output.rotation.clone()),
        ("translation.npy", output.translation.clone()),
    ];
    if config.compat == Compat::AuthorsCode {
        files.push(("odm_q.npy", output.rotation));
        files.push(("odm_t.npy", output.translation));
    }
    for (name, tensor) in files {
        let path = out.join(name);
        ronet_data::output::write_atomic(&path, &npy::tensor_bytes(tensor))?;
        print_stdout(&format!("wrote {}\n", path.display()))?;
    }
    Ok(())
}
