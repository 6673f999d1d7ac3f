//! Range checks of config values: every numeric key of every config file has a valid range,
//! checked at load, and the error names the file, the key and the value.
//! A config type lists its keys in a `check_ranges(prefix, &mut Ranges)` method.

/// The problems found so far, each `key = value: what it must be`.
#[derive(Debug, Default)]
pub struct Ranges {
    problems: Vec<String>,
}

impl Ranges {
    pub fn new() -> Ranges {
        Ranges::default()
    }

    fn require(&mut self, ok: bool, key: &str, value: impl std::fmt::Display, expected: &str) {
        if !ok {
            self.problems
                .push(format!("`{key}` = {value}: must be {expected}"));
        }
    }

    /// Finite (any sign).
    pub fn finite(&mut self, key: &str, v: f64) {
        self.require(v.is_finite(), key, v, "finite");
    }

    /// Finite and > 0.
    pub fn positive(&mut self, key: &str, v: f64) {
        self.require(v.is_finite() && v > 0.0, key, v, "a finite number > 0");
    }

    /// Finite and >= 0.
    pub fn non_negative(&mut self, key: &str, v: f64) {
        self.require(v.is_finite() && v >= 0.0, key, v, "a finite number >= 0");
    }

    /// In `[lo, hi)` (`hi_inclusive`: `[lo, hi]`).
    pub fn within(&mut self, key: &str, v: f64, lo: f64, hi: f64, hi_inclusive: bool) {
        let ok = v >= lo && if hi_inclusive { v <= hi } else { v < hi };
        let bracket = if hi_inclusive { "]" } else { ")" };
        self.require(
            ok,
            key,
            v,
            &format!("in [{}, {}{bracket}", bound(lo), bound(hi)),
        );
    }

    /// In `(0, hi]`.
    pub fn above_zero_up_to(&mut self, key: &str, v: f64, hi: f64) {
        self.require(
            v > 0.0 && v <= hi,
            key,
            v,
            &format!("in (0, {}]", bound(hi)),
        );
    }

    /// An integer at least `min`.
    pub fn at_least(&mut self, key: &str, v: usize, min: usize) {
        self.require(v >= min, key, v, &format!("at least {min}"));
    }

    /// A relation between keys that their single ranges cannot state.
    pub fn relation(&mut self, ok: bool, what: String) {
        if !ok {
            self.problems.push(what);
        }
    }

    /// `Err` with every problem, joined, when there is one.
    pub fn finish(self) -> Result<(), String> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            Err(self.problems.join("; "))
        }
    }
}

/// A bound as people write it: `1e-300`, not its 300 decimal digits.
fn bound(v: f64) -> String {
    if v != 0.0 && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// `prefix.key` (or `key` at the top level).
pub fn key(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_owned()
    } else {
        format!("{prefix}.{name}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_problem_is_named_with_its_value() {
        let mut r = Ranges::new();
        r.positive("a.x", f64::NAN);
        r.non_negative("a.y", 0.0);
        r.within("b", 1.5, 0.0, 1.0, false);
        r.within("c", 1.0, 0.0, 1.0, true);
        r.at_least("d", 0, 1);
        let err = r.finish().unwrap_err();
        assert_eq!(
            err,
            "`a.x` = NaN: must be a finite number > 0; `b` = 1.5: must be in [0, 1); `d` = 0: must be at least 1"
        );
        assert!(Ranges::new().finish().is_ok());
    }

    /// Bounds print as people write them (`optimizer.lr_decay = -0.5` printed its lower bound,
    /// f64::MIN_POSITIVE, as a 330-digit decimal).
    #[test]
    fn bounds_print_short() {
        let mut r = Ranges::new();
        r.above_zero_up_to("optimizer.lr_decay", -0.5, 1.0);
        r.within("e", 2.0, 1e-300, 1.0, true);
        r.above_zero_up_to("f", 0.5, 1.0);
        assert_eq!(
            r.finish().unwrap_err(),
            "`optimizer.lr_decay` = -0.5: must be in (0, 1]; `e` = 2: must be in [1e-300, 1]"
        );
    }
}
