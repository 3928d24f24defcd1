//! Cameras on their own clocks (MODEL.md §3.2): when each captures, when its measurements reach
//! the filter, and the truth between two ticks.
//!
//! A fixed camera c with `cameras[c].rate_hz = r` captures at t = j/r, j = 1, 2, …; the
//! quadrotors' on-board cameras capture together at `sensor.rate_hz`; a camera without a rate
//! captures at the end of every step (the paper's clock). A capture within 1 ns of a tick is at
//! the tick. A measurement reaches the filter `latency_s` after its capture and is fused at the
//! end of the step in which it arrives ([`occtrack_core::estimation::Timeline`]).
//!
//! Between two ticks the truth moves on the straight line between its positions at the ticks
//! (the quadrotors fly their held velocity; the step's motion noise is spread evenly over it),
//! and so does each target; a capture at t_k + s·Δt sees the bodies at p_k + s·(p_{k+1} − p_k).

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::timeline::SAME_INSTANT_S;
use occtrack_core::model::Observer;

/// One camera clock: a fixed camera's, or the on-board cameras' (the last).
#[derive(Debug, Clone)]
struct Clock {
    rate: Option<f64>,
    latency: f64,
    /// The next capture index j (captures at j / rate).
    next: u64,
}

/// The clocks of a scenario's cameras.
#[derive(Debug, Clone)]
pub struct CameraClocks {
    /// The fixed cameras' clocks, then the on-board cameras'.
    clocks: Vec<Clock>,
}

/// One capture instant: its time and which clocks capture then.
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    /// Seconds from the episode's start (the tick itself for a capture within 1 ns of it).
    pub time: f64,
    /// Per clock (fixed cameras in order, then the on-board cameras): whether it captures.
    capturing: Vec<bool>,
}

impl Capture {
    /// Whether `observer` captures at this instant.
    pub fn includes(&self, observer: Observer) -> bool {
        match observer {
            Observer::Camera(c) => self.capturing.get(c).copied().unwrap_or(false),
            Observer::Quadrotor(_) => self.capturing.last().copied().unwrap_or(false),
        }
    }
}

impl CameraClocks {
    /// The clocks of `scenario`'s cameras.
    pub fn new(scenario: &Scenario) -> Self {
        let clock = |rate, latency| Clock { rate, latency, next: 1 };
        let mut clocks: Vec<Clock> = scenario.cameras.iter().map(|c| clock(c.rate_hz, c.latency_s)).collect();
        clocks.push(clock(scenario.sensor.rate_hz, scenario.sensor.latency_s));
        Self { clocks }
    }

    /// The latency of `observer`'s measurements, seconds.
    pub fn latency(&self, observer: Observer) -> f64 {
        match observer {
            Observer::Camera(c) => self.clocks[c].latency,
            Observer::Quadrotor(_) => self.clocks[self.clocks.len() - 1].latency,
        }
    }

    /// How many steps of its past the filter must keep to fuse the latest measurement at its
    /// capture time: the largest latency in steps of `dt`, plus the step it arrives in.
    pub fn window(&self, dt: f64) -> usize {
        let latency = self.clocks.iter().map(|c| c.latency).fold(0.0, f64::max);
        (latency / dt).ceil() as usize + 2
    }

    /// The capture instants of step `k` (t_k, t_{k+1}] of `dt` seconds, in time order. Steps
    /// are asked for in order.
    pub fn captures(&mut self, k: usize, dt: f64) -> Vec<Capture> {
        let end = (k + 1) as f64 * dt;
        let count = self.clocks.len();
        let mut times: Vec<(f64, usize)> = Vec::new();
        for (index, clock) in self.clocks.iter_mut().enumerate() {
            match clock.rate {
                None => times.push((end, index)),
                Some(r) => loop {
                    let t = clock.next as f64 / r;
                    if t > end + SAME_INSTANT_S {
                        break;
                    }
                    times.push((if (t - end).abs() <= SAME_INSTANT_S { end } else { t }, index));
                    clock.next += 1;
                },
            }
        }
        times.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut out: Vec<Capture> = Vec::new();
        for (t, index) in times {
            match out.last_mut() {
                Some(last) if t - last.time <= SAME_INSTANT_S => last.capturing[index] = true,
                _ => {
                    let mut capturing = vec![false; count];
                    capturing[index] = true;
                    out.push(Capture { time: t, capturing });
                }
            }
        }
        out
    }
}

/// The position at fraction `s` ∈ [0, 1] of the way from `a` to `b`.
pub fn between(a: &Vector3<f64>, b: &Vector3<f64>, s: f64) -> Vector3<f64> {
    a + (b - a) * s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 7 Hz camera and 30 Hz on-board cameras over the first 0.3 s of 0.1 s steps: the
    /// instants are j/7 and j/30, the tick-aligned ones (3/30 = 0.1, …) at the ticks exactly.
    #[test]
    fn capture_instants() {
        let sc = Scenario::default().with_setting("sensor.rate_hz", "30").unwrap();
        let mut sc = sc;
        sc.cameras[0].rate_hz = Some(7.0);
        sc.cameras[0].latency_s = 0.25;
        let mut clocks = CameraClocks::new(&sc);
        let mut all = Vec::new();
        for k in 0..3 {
            let caps = clocks.captures(k, 0.1);
            for c in &caps {
                assert!(c.time > k as f64 * 0.1 && c.time <= (k + 1) as f64 * 0.1 + 1e-12, "{c:?} in step {k}");
            }
            all.extend(caps);
        }
        let cams: Vec<f64> = all.iter().filter(|c| c.includes(Observer::Camera(0))).map(|c| c.time).collect();
        assert_eq!(cams, [1.0 / 7.0, 2.0 / 7.0]);
        let onboard: Vec<f64> = all.iter().filter(|c| c.includes(Observer::Quadrotor(2))).map(|c| c.time).collect();
        assert_eq!(onboard.len(), 9);
        assert_eq!(onboard[2], 0.1, "3/30 s is the first tick");
        assert_eq!(onboard[8], 3.0 * 0.1, "9/30 s is the third tick, as the step computes it");
        assert!(all.windows(2).all(|w| w[0].time < w[1].time));
        assert_eq!(clocks.latency(Observer::Camera(0)), 0.25);
        assert_eq!(clocks.window(0.1), 5);
    }

    /// Without a rate a camera captures at every tick.
    #[test]
    fn the_papers_clock() {
        let mut clocks = CameraClocks::new(&Scenario::default());
        for k in 0..5 {
            let caps = clocks.captures(k, 0.1);
            assert_eq!(caps.len(), 1);
            assert_eq!(caps[0].time, (k + 1) as f64 * 0.1);
            assert!(caps[0].includes(Observer::Camera(0)) && caps[0].includes(Observer::Quadrotor(0)));
        }
    }
}
