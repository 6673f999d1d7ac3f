//! `ronet-data`: generate synthetic VoD data, inspect data roots and bags, convert bags.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use ronet_data::PreprocessConfig;
use ronet_data::output::print_stdout;
use ronet_data::synth::{Profile, ProfileName, SynthOptions, generate};

#[derive(Parser, Debug)]
#[command(
    name = "ronet-data",
    version,
    about = "Radar data for ronet: synthesize VoD-format data, inspect data roots and ROS bags, convert bags to radar-sequence folders"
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
        /// Further training drives after the --sequences ones: those and their split stay
        /// byte-identical to a tree without them (train on more drives, score on the same test).
        #[arg(long, default_value_t = 0)]
        extra_train: usize,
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
    /// Report frames, sequences, cuts and statistics of a VoD root or radar-sequence folder(s);
    /// for a ROS bag (.bag) or MCAP file, its topics, types, counts, rates and point fields.
    Inspect {
        /// A VoD root, a synthetic tree, a radar-sequence folder, a folder of them, or a bag.
        root: PathBuf,
        /// One JSON object per line (frames, sequences, cuts, summary).
        #[arg(long)]
        json: bool,
    },
    /// Convert the radar scans of a ROS 1 bag or MCAP file into a radar-sequence folder, in one
    /// pass: scans in stamp order, each with the sensor pose interpolated at its stamp.
    Convert {
        /// The bag (.bag or .mcap).
        bag: PathBuf,
        #[command(flatten)]
        select: ronet_data::bag::BagArgs,
        /// The radar-sequence folder to write (whole or not at all); it must not exist or be
        /// empty, or be a folder an earlier `convert` wrote.
        #[arg(long)]
        out: PathBuf,
    },
    /// Write one sequence of a data root as a bag (scans as PointCloud2 on /radar/points, ground
    /// truth as nav_msgs/Odometry on /odom, the mounting on /tf_static): test data for bag
    /// pipelines, and the round trip `convert` is checked with.
    Export {
        /// A VoD root, a synthetic tree, or radar-sequence folder(s).
        root: PathBuf,
        /// The sequence to write (as `inspect` names it).
        #[arg(long)]
        seq: String,
        /// The bag to write: .bag (ROS 1) or .mcap (ROS 2); an existing file is not replaced.
        #[arg(long)]
        out: PathBuf,
        /// Chunk compression: none, lz4, bz2 (ROS 1) or zstd (MCAP).
        #[arg(long, default_value = "none")]
        compression: String,
        /// Write the drive N times end to end (a long bag for throughput tests).
        #[arg(long, default_value_t = 1)]
        repeat: usize,
    },
}

fn run() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Synth {
            out,
            profile,
            sequences,
            extra_train,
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
                extra_train,
                frames,
                seed,
            };
            let report = generate(&out, &options, force).context("synth failed")?;
            print_stdout(&format!(
                "wrote {} frames ({} sequences, profile {}) to {} in {:.1} s ({:.0} frames/s)\n\n",
                report.frames,
                options.drives(),
                profile.name(),
                report.out.display(),
                report.seconds,
                report.frames_per_second()
            ))?;
            print_stdout(&report.stats.to_table())?;
        }
        Command::Inspect { root, json } if root.is_file() => {
            let summary = ronet_data::bag::inspect(&root)
                .with_context(|| format!("cannot inspect {}", root.display()))?;
            if json {
                anyhow::bail!("--json is for data roots; a bag prints its topic table");
            }
            print_stdout(&summary.to_text())?;
        }
        Command::Convert { bag, select, out } => {
            let options = select.options().map_err(anyhow::Error::msg)?;
            ronet_data::output::check_not_an_input(&out, &[bag.as_path()])?;
            let report = ronet_data::bag::convert(&bag, &options, &out)
                .with_context(|| format!("cannot convert {}", bag.display()))?;
            print_stdout(&format!("{}\n", report.to_text()))?;
        }
        Command::Export {
            root,
            seq,
            out,
            compression,
            repeat,
        } => {
            use ronet_data::bag::{BagFormat, write};
            let format = match out.extension().and_then(|e| e.to_str()) {
                Some("bag") => BagFormat::Ros1,
                Some("mcap") => BagFormat::Mcap,
                _ => anyhow::bail!("{}: the name must end in .bag or .mcap", out.display()),
            };
            if out.exists() {
                anyhow::bail!("{}: exists; not replacing it", out.display());
            }
            let compression =
                write::BagCompression::parse(&compression).map_err(anyhow::Error::msg)?;
            let set = ronet_data::load_sequences(&root)?;
            let sequence = set
                .sequences
                .iter()
                .find(|s| s.name == seq)
                .with_context(|| {
                    let names: Vec<&str> = set.sequences.iter().map(|s| s.name.as_str()).collect();
                    format!(
                        "{}: no sequence `{seq}` (it has {})",
                        root.display(),
                        names.join(", ")
                    )
                })?;
            let options = write::ExportOptions {
                format,
                compression,
                repeat,
                ..Default::default()
            };
            write::export(sequence, &out, &options)?;
            print_stdout(&format!(
                "wrote {} scans of {seq} to {} ({}, chunks {compression:?})\n",
                sequence.len() * repeat.max(1),
                out.display(),
                format.name()
            ))?;
        }
        Command::Inspect { root, json } => {
            let report = ronet_data::inspect::inspect(&root, &PreprocessConfig::default())
                .with_context(|| format!("cannot inspect {}", root.display()))?;
            print_stdout(&if json {
                report.to_json_lines()
            } else {
                report.to_text()
            })?;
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
