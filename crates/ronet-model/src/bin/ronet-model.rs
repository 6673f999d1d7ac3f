//! `ronet-model summary --preset paper`: parameters per module and FLOPs per frame pair;
//! `ronet-model config --preset small`: a preset's complete config TOML.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use burn::prelude::*;
use clap::{Parser, Subcommand};
use ronet_model::{ModelConfig, Summary};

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
                Some(path) => {
                    let text = std::fs::read_to_string(&path)
                        .with_context(|| format!("reading {}", path.display()))?;
                    ModelConfig::from_toml(&text, &path.display().to_string())?
                }
                None => ModelConfig::preset(&preset)?,
            };
            let model = config.init(&Device::flex());
            print!("{}", Summary::of(&model));
        }
        Command::Config { preset } => print!("{}", ModelConfig::preset(&preset)?.to_toml()),
    }
    Ok(())
}
