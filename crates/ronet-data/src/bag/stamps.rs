//! Which clock times a topic's scans: the messages' `header.stamp` or the bag's record times (when
//! the recorder received each message).
//!
//! Drivers fill `header.stamp` themselves, and some leave it unusable: the TI mmWave ROS driver
//! publishes every scan with the same stamp. The record times always increase with the messages
//! but carry the transport's latency and jitter. `auto` takes the header stamps where they can order
//! the scans and sit near the record times, and the record times otherwise, with a note that names
//! the topic and why.

use std::fmt;

/// `--stamps`: the clock of the scan times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum StampSource {
    /// The header stamps where they are usable, else the record times (with a note).
    #[default]
    Auto,
    /// The messages' `header.stamp`.
    Header,
    /// The bag's record (receive) times.
    Receive,
}

/// The clock a topic's scans were timed with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    Header,
    Receive,
}

impl fmt::Display for Clock {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Clock::Header => "header stamps",
            Clock::Receive => "record times",
        })
    }
}

/// The header stamps' offset from the record times may wander by this much (transport jitter and
/// queueing; a driver's clock that counts frames or restarts does not stay within it).
pub const MAX_OFFSET_SPREAD_NS: i64 = 1_000_000_000;
/// … and sit at most this far from them (a sensor clock of another epoch cannot be matched with
/// ground truth on the recorder's clock).
pub const MAX_OFFSET_NS: i64 = 60_000_000_000;

/// Why the header stamps of a topic cannot time its scans, or `None` when they can: `header` and
/// `receive` are the scans' two times in read order.
pub fn header_problem(header: &[i64], receive: &[i64]) -> Option<String> {
    let n = header.len();
    if n < 2 {
        return None;
    }
    if header.iter().all(|&s| s == 0) {
        return Some(format!("all {n} header stamps are 0"));
    }
    let mut sorted = header.to_vec();
    sorted.sort_unstable();
    let repeats = sorted.windows(2).filter(|w| w[0] == w[1]).count();
    if repeats == n - 1 {
        return Some(format!(
            "all {n} header stamps are the same ({:.3} s)",
            header[0] as f64 * 1e-9
        ));
    }
    if repeats > 0 {
        return Some(format!(
            "{repeats} of {n} header stamps repeat an earlier one"
        ));
    }
    let mut offsets: Vec<i64> = header.iter().zip(receive).map(|(h, r)| h - r).collect();
    offsets.sort_unstable();
    let median = offsets[n / 2];
    let spread = offsets[n - 1] - offsets[0];
    if spread > MAX_OFFSET_SPREAD_NS {
        return Some(format!(
            "the header stamps' offset from the record times varies by {:.3} s",
            spread as f64 * 1e-9
        ));
    }
    if median.abs() > MAX_OFFSET_NS {
        return Some(format!(
            "the header stamps are {:.1} s from the record times",
            median as f64 * 1e-9
        ));
    }
    None
}

/// The clock for `source`, and a note when `auto` did not take the header stamps. `Err` when the
/// header stamps were asked for and cannot time the scans: the message names `--stamps receive`.
pub fn choose(
    source: StampSource,
    topic: &str,
    header: &[i64],
    receive: &[i64],
) -> Result<(Clock, Option<String>), String> {
    match source {
        StampSource::Receive => Ok((Clock::Receive, None)),
        StampSource::Header => match header_problem(header, receive) {
            None => Ok((Clock::Header, None)),
            Some(problem) => Err(format!(
                "topic `{topic}`: {problem}, so they cannot time its scans; pass --stamps receive \
                 to time them by the bag's record times"
            )),
        },
        StampSource::Auto => Ok(match header_problem(header, receive) {
            None => (Clock::Header, None),
            Some(problem) => (
                Clock::Receive,
                Some(format!(
                    "topic `{topic}`: {problem}; its scans are timed by the bag's record times \
                     (--stamps receive)"
                )),
            ),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn receive(n: usize) -> Vec<i64> {
        (0..n as i64)
            .map(|k| 1_700_000_000_000 * MS + k * 100 * MS)
            .collect()
    }

    #[test]
    fn unusable_header_stamps_are_named() {
        let r = receive(5);
        let problem = |h: &[i64]| header_problem(h, &r).unwrap_or_default();
        assert!(problem(&[0; 5]).contains("all 5 header stamps are 0"));
        assert!(problem(&[7 * MS; 5]).contains("are the same"));
        let repeated: Vec<i64> = r.iter().map(|t| t - t % (200 * MS)).collect();
        assert!(
            problem(&repeated).contains("repeat an earlier one"),
            "{repeated:?}"
        );
        // A frame counter: increasing, but nowhere near the record times' spacing.
        let r = receive(20);
        let counter: Vec<i64> = (0..20).collect();
        let problem = |h: &[i64]| header_problem(h, &r).unwrap_or_default();
        assert!(
            problem(&counter).contains("varies by 1.9"),
            "{}",
            problem(&counter)
        );
        // Another epoch: the sensor's boot time.
        let boot: Vec<i64> = (0..20).map(|k| 3_600_000 * MS + k * 100 * MS).collect();
        assert!(
            problem(&boot).contains("s from the record times"),
            "{}",
            problem(&boot)
        );
    }

    #[test]
    fn usable_header_stamps_are_kept_even_when_they_lag() {
        let r = receive(5);
        let lagging: Vec<i64> = r.iter().map(|t| t - 80 * MS).collect();
        assert_eq!(header_problem(&lagging, &r), None);
        let jittered: Vec<i64> = r
            .iter()
            .zip([3, -2, 5, 0, 1])
            .map(|(t, j)| t - j * MS)
            .collect();
        assert_eq!(header_problem(&jittered, &r), None);
        assert_eq!(
            choose(StampSource::Auto, "/radar", &lagging, &r),
            Ok((Clock::Header, None))
        );
    }

    #[test]
    fn auto_falls_back_with_a_note_and_header_refuses_naming_receive() {
        let r = receive(4);
        let (clock, note) = choose(StampSource::Auto, "/ti", &[5; 4], &r).unwrap();
        assert_eq!(clock, Clock::Receive);
        assert!(note.unwrap().contains("`/ti`"));
        let err = choose(StampSource::Header, "/ti", &[5; 4], &r).unwrap_err();
        assert!(
            err.contains("--stamps receive") && err.contains("`/ti`"),
            "{err}"
        );
        assert_eq!(
            choose(StampSource::Receive, "/ti", &[5; 4], &r),
            Ok((Clock::Receive, None))
        );
    }
}
