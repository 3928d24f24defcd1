//! Across-seed statistics (MODEL.md §10): mean and 95% confidence interval with Student's t
//! (n − 1 degrees of freedom).

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

/// The median of `values` (the mean of the two middle ones for an even count); `None` when
/// empty.
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) })
}

/// Mean and 95% confidence half-width of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    /// Sample mean.
    pub mean: f64,
    /// Half-width of the 95% confidence interval of the mean (NaN for fewer than 2 values).
    pub ci: f64,
    /// Number of values.
    pub n: usize,
}

impl MeanCi {
    /// Statistics of `values`.
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        if n == 0 {
            return Self { mean: f64::NAN, ci: f64::NAN, n };
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        if n < 2 {
            return Self { mean, ci: f64::NAN, n };
        }
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let t =
            StudentsT::new(0.0, 1.0, (n - 1) as f64).expect("n ≥ 2 gives a valid t distribution").inverse_cdf(0.975);
        Self { mean, ci: t * (var / n as f64).sqrt(), n }
    }

    /// Whether the statistic exists: at least 2 values and a finite mean and interval. A
    /// figure that is not available is written as such and decides no verdict.
    pub fn available(&self) -> bool {
        self.n >= 2 && self.mean.is_finite() && self.ci.is_finite()
    }

    /// `mean ± ci` with `digits` decimals; "n/a" for what is not available (no values, a
    /// non-finite mean, or an interval over fewer than 2 values).
    pub fn pm(&self, digits: usize) -> String {
        self.pm_with(|v| format!("{v:.digits$}"))
    }

    /// `mean ± ci`, each formatted by `f`, with "n/a" as in [`MeanCi::pm`].
    pub fn pm_with(&self, f: impl Fn(f64) -> String) -> String {
        match (self.mean.is_finite(), self.available()) {
            (false, _) => "n/a".to_owned(),
            (true, true) => format!("{} ± {}", f(self.mean), f(self.ci)),
            (true, false) => format!("{} ± n/a", f(self.mean)),
        }
    }

    /// Lower end of the interval.
    pub fn lo(&self) -> f64 {
        self.mean - self.ci
    }

    /// Upper end of the interval.
    pub fn hi(&self) -> f64 {
        self.mean + self.ci
    }

    /// Whether the two 95% intervals are disjoint (a conservative "significant difference").
    pub fn separated_from(&self, other: &MeanCi) -> bool {
        self.hi() < other.lo() || other.hi() < self.lo()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        // Sample 1..=10: mean 5.5, s = 3.0277, t_{0.975, 9} = 2.2622 (tables).
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        let m = MeanCi::of(&v);
        assert!((m.mean - 5.5).abs() < 1e-12);
        assert!((m.ci - 2.262157 * 3.0276504 / 10f64.sqrt()).abs() < 1e-5);
        assert!(MeanCi::of(&[1.0]).ci.is_nan());
        assert!(m.available() && !MeanCi::of(&[1.0]).available() && !MeanCi::of(&[]).available());
        assert!(!MeanCi::of(&[1.0, f64::INFINITY]).available());
        assert_eq!(MeanCi::of(&[1.0]).pm(2), "1.00 ± n/a");
        assert_eq!(MeanCi::of(&[]).pm(2), "n/a");
    }

    #[test]
    fn median_of_odd_even_and_empty_samples() {
        // By hand: the middle value, the mean of the two middle ones, none.
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[]), None);
    }
}
