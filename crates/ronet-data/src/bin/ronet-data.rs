//! `ronet-data`: generate synthetic VoD data and inspect data roots.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use ronet_data::PreprocessConfig;
use ronet_data::synth::{Profile, ProfileName, SynthOptions, generate};

#[derive(Parser, Debug)]
#[command(
    name = "ronet-data",
    version,
    about = "Radar data for ronet: synthesize VoD-format data, inspect data roots"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate street scenes and write a complete VoD tree plus clips.toml.
    Synth {
        /// The folder to write (a VoD root: radar/training/{velodyne,calib,pose}, clips.toml,
        /// synth.toml); it must not exist or be empty, unless --force.
        #[arg(long)]
        out: PathBuf,
        /// Scene and sensor preset.
        #[arg(long, value_enum, default_value = "vod-like")]
        profile: ProfileName,
        /// Number of drives (clips); the split assigns train, validation and test among them.
        #[arg(long, default_value_t = 5)]
        sequences: usize,
        /// Frames per drive, at 13 Hz.
        #[arg(long, default_value_t = 300)]
        frames: usize,
        /// Seed of the simulation: the same seed and options give byte-identical trees.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A complete profile as TOML (see the `[profile]` table of a tree's synth.toml) instead of
        /// the preset named by --profile.
        #[arg(long)]
        profile_file: Option<PathBuf>,
        /// Replace OUT if it is a tree an earlier `synth` wrote (never a file or another folder).
        #[arg(long)]
        force: bool,
    },
    /// Report frames, sequences, cuts and statistics of a VoD root or radar-sequence folder(s).
    Inspect {
        /// A VoD root, a synthetic tree, a radar-sequence folder, or a folder of them.
        root: PathBuf,
        /// One JSON object per line (frames, sequences, cuts, summary).
        #[arg(long)]
        json: bool,
    },
}

fn run() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Synth {
            out,
            profile,
            sequences,
            frames,
            seed,
            profile_file,
            force,
        } => {
            let custom = match &profile_file {
                Some(path) => Some(Profile::read(path)?),
                None => None,
            };
            let options = SynthOptions {
                profile,
                custom,
                sequences,
                frames,
                seed,
            };
            let report = generate(&out, &options, force).context("synth failed")?;
            println!(
                "wrote {} frames ({} sequences, profile {}) to {} in {:.1} s ({:.0} frames/s)\n",
                report.frames,
                sequences,
                profile.name(),
                report.out.display(),
                report.seconds,
                report.frames_per_second()
            );
            print!("{}", report.stats.to_table());
        }
        Command::Inspect { root, json } => {
            let report = ronet_data::inspect::inspect(&root, &PreprocessConfig::default())
                .with_context(|| format!("cannot inspect {}", root.display()))?;
            print!(
                "{}",
                if json {
                    report.to_json_lines()
                } else {
                    report.to_text()
                }
            );
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
