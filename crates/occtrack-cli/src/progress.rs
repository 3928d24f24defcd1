//! Progress of long work on stderr: a bar on a terminal, a line now and then otherwise (a log
//! file, CI, a pipe), both with the time left estimated from the progress measured so far.
//!
//! indicatif's own `{eta}` follows a short moving window of the rate, which the first seconds
//! of a study (calibration, the most expensive configurations first) throw far off ("76 min
//! left" for a study that ends in 5 s); the estimate here is the elapsed time scaled by the
//! work left over the work done, shown only once there is enough done to scale.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// How often a line is printed when stderr is not a terminal (`OCCTRACK_PROGRESS_S`, seconds;
/// default 30).
fn line_interval() -> Duration {
    let s = std::env::var("OCCTRACK_PROGRESS_S").ok().and_then(|v| v.parse::<f64>().ok());
    Duration::from_secs_f64(s.filter(|s| s.is_finite() && *s >= 0.0).unwrap_or(30.0))
}

/// `d` in words a person reads at a glance: `45 s`, `3 min 20 s`, `1 h 5 min`.
pub fn duration_words(d: Duration) -> String {
    let s = d.as_secs_f64().round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {} s", s / 60, s % 60),
        _ => format!("{} h {} min", s / 3600, (s % 3600) / 60),
    }
}

/// The time left after `done` of `total` units in `elapsed`, once it can be estimated (at
/// least 1 % done and 3 s elapsed).
pub fn time_left(elapsed: Duration, done: u64, total: u64) -> Option<Duration> {
    if done == 0 || total == 0 || done * 100 < total || elapsed < Duration::from_secs(3) {
        return None;
    }
    Some(elapsed.mul_f64(total.saturating_sub(done) as f64 / done as f64))
}

struct State {
    start: Instant,
    pos: u64,
    last_line: Instant,
}

/// One long job's progress.
pub struct Progress {
    bar: ProgressBar,
    what: String,
    unit: &'static str,
    len: u64,
    lines: Option<Duration>,
    state: Mutex<State>,
}

impl Progress {
    /// Progress of `what` over `len` units called `unit` (steps, runs); with an empty `unit`
    /// (units of work that mean nothing to a reader) only the percentage is shown.
    pub fn new(what: &str, len: u64, unit: &'static str) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = if terminal { ProgressBar::new(len) } else { ProgressBar::hidden() };
        let counts = if unit.is_empty() { String::new() } else { format!("{{pos}}/{{len}} {unit} ") };
        bar.set_style(
            ProgressStyle::with_template(&format!("{{spinner}} {what} [{{bar:40}}] {{percent}}% {counts}{{msg}}"))
                .expect("valid template")
                .progress_chars("=> "),
        );
        let now = Instant::now();
        Self {
            bar,
            what: what.to_owned(),
            unit,
            len,
            lines: (!terminal).then(line_interval),
            state: Mutex::new(State { start: now, pos: 0, last_line: now }),
        }
    }

    /// `k` more units done.
    pub fn inc(&self, k: u64) {
        if let Ok(mut s) = self.state.lock() {
            let pos = s.pos + k;
            self.update(&mut s, pos);
        }
    }

    /// `pos` units done in all (0 starts the clock again: a study restarted from scratch).
    pub fn set_position(&self, pos: u64) {
        if let Ok(mut s) = self.state.lock() {
            self.update(&mut s, pos);
        }
    }

    fn update(&self, s: &mut State, pos: u64) {
        let now = Instant::now();
        if pos == 0 {
            s.start = now;
        }
        s.pos = pos;
        let elapsed = now - s.start;
        let left = time_left(elapsed, pos, self.len);
        let clock = match left {
            Some(l) => format!("{} elapsed, about {} left", duration_words(elapsed), duration_words(l)),
            None => format!("{} elapsed, estimating the time left", duration_words(elapsed)),
        };
        self.bar.set_position(pos);
        self.bar.set_message(format!("({clock})"));
        if let Some(every) = self.lines
            && now - s.last_line >= every
            && pos < self.len
        {
            s.last_line = now;
            let percent = (pos * 100).checked_div(self.len).unwrap_or(100);
            if self.unit.is_empty() {
                eprintln!("{}: {percent}%, {clock}", self.what);
            } else {
                eprintln!("{}: {percent}% ({pos}/{} {}), {clock}", self.what, self.len, self.unit);
            }
        }
    }

    /// The work is done: the bar is cleared.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_left_scales_the_elapsed_time_by_the_work_left() {
        let s = Duration::from_secs;
        // 25 % done in 60 s: 180 s left.
        assert_eq!(time_left(s(60), 25, 100), Some(s(180)));
        // Too little done, or too early, to scale: no estimate rather than a wild one.
        assert_eq!(time_left(s(60), 0, 100), None);
        assert_eq!(time_left(s(60), 5, 1000), None);
        assert_eq!(time_left(s(2), 50, 100), None);
        assert_eq!(time_left(s(60), 100, 100), Some(s(0)));
        assert_eq!(duration_words(s(45)), "45 s");
        assert_eq!(duration_words(s(200)), "3 min 20 s");
        assert_eq!(duration_words(s(3900)), "1 h 5 min");
    }
}
