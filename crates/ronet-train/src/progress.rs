//! What a run shows while it trains: the epoch and step progress bars (drawn to stderr on a
//! terminal, hidden otherwise) and the process's peak memory for the epoch summaries.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Peak resident set size (Linux `VmHWM`).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The progress bars: the epochs' and the steps', drawn together.
pub(crate) struct Bars {
    pub(crate) multi: MultiProgress,
    pub(crate) epoch: ProgressBar,
    pub(crate) step: ProgressBar,
}

pub(crate) fn bars(progress: bool, epochs: usize) -> Bars {
    let multi = MultiProgress::with_draw_target(if progress {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let epoch_bar = multi.add(ProgressBar::new(epochs as u64));
    epoch_bar.set_style(
        ProgressStyle::with_template("epoch {pos}/{len} [{elapsed_precise} | eta {eta}] {msg}")
            .expect("valid template"),
    );
    let step_bar = multi.add(ProgressBar::new(0));
    step_bar.set_style(
        ProgressStyle::with_template("  step {pos}/{len} {bar:30} [{elapsed} | eta {eta}] {msg}")
            .expect("valid template"),
    );
    Bars {
        multi,
        epoch: epoch_bar,
        step: step_bar,
    }
}
