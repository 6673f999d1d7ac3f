//! `cargo bench --workspace --bench bags [-- MB]`: reading throughput of bags, uncompressed and
//! compressed, ROS 1 and MCAP: a synthetic drive exported end to end until the bag holds about
//! MB megabytes (default 64), then the median of 3 passes of `inspect` (every message visited,
//! PointCloud2 headers decoded) and of `convert` (every scan decoded, posed and written as a
//! radar-sequence folder), in MB/s of bag and scans/s.

use std::time::{Duration, Instant};

use ronet_data::bag::write::{BagCompression, ExportOptions, export};
use ronet_data::bag::{BagFormat, BagOptions, convert, inspect};
use ronet_data::synth::{SynthOptions, generate};

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn main() {
    let mb: f64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(64.0);
    let tmp = tempfile::tempdir().unwrap();
    let tree = tmp.path().join("synth");
    let options = SynthOptions::vod_like(1, 300, 0);
    generate(&tree, &options, false).unwrap();
    let drive = &ronet_data::load_sequences(&tree).unwrap().sequences[0];
    // One lap of 300 scans is about 2.7 MB uncompressed.
    let repeat = (mb / 2.7).ceil().max(1.0) as usize;
    println!(
        "| bag | size (MB) | scans | inspect MB/s | inspect scans/s | convert MB/s | convert scans/s |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for (format, compression, ext) in [
        (BagFormat::Ros1, BagCompression::None, "bag"),
        (BagFormat::Ros1, BagCompression::Lz4, "bag"),
        (BagFormat::Ros1, BagCompression::Bz2, "bag"),
        (BagFormat::Mcap, BagCompression::None, "mcap"),
        (BagFormat::Mcap, BagCompression::Lz4, "mcap"),
        (BagFormat::Mcap, BagCompression::Zstd, "mcap"),
    ] {
        let bag = tmp.path().join(format!("drive-{compression:?}.{ext}"));
        let export_options = ExportOptions {
            format,
            compression,
            repeat,
            ..Default::default()
        };
        export(drive, &bag, &export_options).unwrap();
        let size_mb = std::fs::metadata(&bag).unwrap().len() as f64 / 1e6;
        let scans = drive.len() * repeat;
        let mut inspect_times = Vec::new();
        let mut convert_times = Vec::new();
        for i in 0..3 {
            let start = Instant::now();
            let summary = inspect(&bag).unwrap();
            inspect_times.push(start.elapsed());
            assert!(summary.topics.iter().any(|t| t.count == scans));
            let out = tmp.path().join(format!("out-{i}"));
            let gt = BagOptions {
                gt_topic: Some("/odom".into()),
                ..Default::default()
            };
            let start = Instant::now();
            let report = convert(&bag, &gt, &out).unwrap();
            convert_times.push(start.elapsed());
            assert_eq!(report.frames, scans);
            std::fs::remove_dir_all(&out).unwrap();
        }
        let (ti, tc) = (
            median(inspect_times).as_secs_f64(),
            median(convert_times).as_secs_f64(),
        );
        println!(
            "| {} {compression:?} | {size_mb:.1} | {scans} | {:.0} | {:.0} | {:.0} | {:.0} |",
            format.name(),
            size_mb / ti,
            scans as f64 / ti,
            size_mb / tc,
            scans as f64 / tc
        );
        std::fs::remove_file(&bag).unwrap();
    }
}
