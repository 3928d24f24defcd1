//! The number formats of every table occtrack writes, in one place. Each keeps the bytes of
//! the files written with it; a table picks the one its readers need.
//!
//! * [`shortest`]: the shortest decimal that reads back to the same bits (Rust's `Display`
//!   for `f64`), empty when not finite: journals and tables read back by programs (the
//!   sweep's `runs.csv`, the communication and team tables).
//! * [`scientific`]: seven significant digits in scientific notation, empty when not finite:
//!   the study tables (`runs.csv`, `table1.csv`, the figure CSVs), aligned and compact.
//! * [`exact`]: the shortest round-trip form that always shows a decimal point or exponent
//!   (Rust's `Debug`): a run's `steps.csv` and `measurements.csv`, whose numbers an
//!   independent filter replays to 1e-9 (an episode never writes a non-finite number: it
//!   stops with an error first).

/// The shortest round-trip decimal of `v`; empty when `v` is not finite.
pub fn shortest(v: f64) -> String {
    if v.is_finite() { format!("{v}") } else { String::new() }
}

/// [`shortest`] of a value that may be missing (empty).
pub fn shortest_opt(v: Option<f64>) -> String {
    v.map_or(String::new(), shortest)
}

/// `v` with seven significant digits in scientific notation (`1.234568e-2`); empty when not
/// finite.
pub fn scientific(v: f64) -> String {
    if v.is_finite() { format!("{v:.6e}") } else { String::new() }
}

/// The shortest round-trip form of `v` with a decimal point or exponent (`1.0`, `2.5e-7`).
pub fn exact(v: f64) -> String {
    format!("{v:?}")
}

/// `n` and its noun, singular for one: `count(1, "seed")` is `1 seed`, `count(3, "seed")`
/// `3 seeds` (every noun occtrack counts takes an s).
pub fn count(n: usize, noun: &str) -> String {
    if n == 1 { format!("1 {noun}") } else { format!("{n} {noun}s") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_count_of_one_is_singular() {
        assert_eq!(count(1, "seed"), "1 seed");
        assert_eq!(count(0, "seed"), "0 seeds");
        assert_eq!(count(10, "safety intervention"), "10 safety interventions");
    }

    #[test]
    fn formats_read_back_or_stay_empty() {
        let x = 0.1 + 0.2;
        assert_eq!(shortest(x).parse::<f64>().unwrap().to_bits(), x.to_bits());
        assert_eq!(exact(x).parse::<f64>().unwrap().to_bits(), x.to_bits());
        assert_eq!((shortest(1.0), exact(1.0)), ("1".to_owned(), "1.0".to_owned()));
        assert_eq!(scientific(0.012345678), "1.234568e-2");
        for bad in [f64::NAN, f64::INFINITY] {
            assert_eq!((shortest(bad), scientific(bad)), (String::new(), String::new()));
        }
        assert_eq!(shortest_opt(None), "");
    }
}
