//! How a quadrotor's velocity follows its command (MODEL.md §2.1): at once (the paper's) or
//! with a first-order lag and an acceleration bound, after a latency of whole steps.
//!
//! The command u_k sent at step k is executed at step k + L (L = `quadrotor.latency_steps`;
//! before the first command arrives the executed command is 0, hover). With the executed
//! command c_k the quadrotor flies, during step k, the velocity
//!
//! ```text
//! velocity:     w_k = c_k
//! first-order:  w_k = v_k + sat(α (c_k − v_k), r),   v_{k+1} = w_k,
//!               α = 1 − exp(−Δt/τ),  r = a_max Δt,  sat(d, r) = d · min(1, r/‖d‖)
//! ```
//!
//! and its position moves by w_k Δt (plus the motion noise of §2). The first-order form is
//! the exact response of τ v̇ + v = c over one step with the command held, its change in
//! velocity clipped to what `a_max` allows in a step (by norm: the bound keeps the change's
//! direction). With τ → 0 and a_max → ∞ it becomes the velocity model, w_k = c_k.
//!
//! The velocity is a deterministic function of the commands sent (the truth's motion noise
//! acts on the position, §2), so a team that knows its commands knows its velocities: the
//! filter and the planner carry them beside the joint state, in an [`ActuatorState`], instead of
//! as a block of Σ whose covariance would stay zero (a singular Σ the information-form
//! propagation cannot invert).
//!
//! **The planner's chain rule.** Over a horizon with executed commands c_0…c_{h−1} (the L
//! queued ones, then the plan's), write d_l = α(c_l − v_l) and S_l = ∂sat/∂d at d_l (I inside
//! the bound, (r/‖d‖)(I − d̂ d̂ᵀ) outside). Then ∂w_l/∂c_l = α S_l and ∂w_{l+1}/∂w_l =
//! I − α S_{l+1}, so with g_l = ∂J/∂w_l the adjoint μ_{h−1} = g_{h−1},
//! μ_l = g_l + (I − α S_{l+1}) μ_{l+1} gives ∂J/∂c_l = α S_l μ_l (S is symmetric), and the
//! plan's command u_m, executed at m + L, gets ∂J/∂c_{m+L} (nothing when m + L ≥ h). Checked
//! against finite differences in the tests below.
//!
//! **Braking.** From velocity v with every later command 0, the velocity keeps its direction
//! and its speed falls (by at most r a step), so the quadrotor stops on the segment from its
//! position to the point v·β(‖v‖) ahead, β(s) = Δt Σ_{j≥1} s_j / s with s_j the speeds of the
//! braking steps ([`Actuation::braking_factor`]; 0 for the velocity model). The safety layer
//! keeps that segment clear (MODEL.md §11.3).

use std::collections::VecDeque;

use nalgebra::{Matrix3, Vector3};

use crate::settings::{QuadrotorDynamics, Scenario};

/// The actuator model of one scenario: how executed velocities follow sent commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// Velocity (at once) or first-order.
    pub dynamics: QuadrotorDynamics,
    /// α = 1 − exp(−Δt/τ).
    pub alpha: f64,
    /// r = a_max Δt, the largest change of velocity in one step, m/s.
    pub reach: f64,
    /// L, steps between sending and executing a command.
    pub latency: usize,
    /// Δt, s.
    pub dt: f64,
}

/// What a team knows of its actuators at one step: each quadrotor's velocity (that of the
/// step just flown) and the commands sent but not yet executed.
#[derive(Debug, Clone, PartialEq)]
pub struct ActuatorState {
    /// v_i, the velocity each quadrotor flew during the last step (0 at the start), m/s.
    pub velocity: Vec<Vector3<f64>>,
    /// The L command sets sent and not yet executed, oldest (executed next) first.
    pub queue: VecDeque<Vec<Vector3<f64>>>,
}

impl Actuation {
    /// The actuator model of `scenario`'s `[quadrotor]` at its `world.dt`.
    pub fn from_scenario(scenario: &Scenario) -> Self {
        let q = &scenario.quadrotor;
        let dt = scenario.world.dt;
        Self {
            dynamics: q.dynamics,
            alpha: -(-dt / q.tau_s).exp_m1(),
            reach: q.a_max * dt,
            latency: q.latency_steps,
            dt,
        }
    }

    /// Whether an executed velocity always equals the command just sent (the velocity model
    /// without latency, the paper's): every caller then passes commands on unchanged.
    pub fn is_immediate(&self) -> bool {
        self.dynamics == QuadrotorDynamics::Velocity && self.latency == 0
    }

    /// The state of `n` quadrotors at rest with nothing sent yet: L hover commands queued.
    pub fn at_rest(&self, n: usize) -> ActuatorState {
        ActuatorState {
            velocity: vec![Vector3::zeros(); n],
            queue: (0..self.latency).map(|_| vec![Vector3::zeros(); n]).collect(),
        }
    }

    /// The velocity flown during a step from velocity `v` under the executed command `c`.
    pub fn respond(&self, v: &Vector3<f64>, c: &Vector3<f64>) -> Vector3<f64> {
        match self.dynamics {
            QuadrotorDynamics::Velocity => *c,
            QuadrotorDynamics::FirstOrder => v + saturate(&((c - v) * self.alpha), self.reach),
        }
    }

    /// Sends `commands` (one per quadrotor) and executes one step: returns the velocities
    /// flown during it and advances `state`.
    pub fn step(&self, state: &mut ActuatorState, commands: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        state.queue.push_back(commands.to_vec());
        let executed = state.queue.pop_front().expect("the command just sent is queued");
        let flown: Vec<Vector3<f64>> = state.velocity.iter().zip(&executed).map(|(v, c)| self.respond(v, c)).collect();
        state.velocity.clone_from(&flown);
        flown
    }

    /// The executed command of horizon step `l` (0-based) for quadrotor `i`: a queued one for
    /// l < L, else the plan's command `l − L` (`commands`: h·n, step-major).
    fn executed<'a>(
        &self,
        state: &'a ActuatorState,
        commands: &'a [Vector3<f64>],
        n: usize,
        l: usize,
        i: usize,
    ) -> &'a Vector3<f64> {
        if l < self.latency { &state.queue[l][i] } else { &commands[(l - self.latency) * n + i] }
    }

    /// The velocities flown over a horizon of `commands.len() / n` steps when `commands`
    /// (step-major, n per step) are sent one step after another from `state`: written into
    /// `flown` (same layout). With [`Self::is_immediate`], a copy of `commands`.
    pub fn rollout(&self, state: &ActuatorState, commands: &[Vector3<f64>], flown: &mut Vec<Vector3<f64>>) {
        let n = state.velocity.len();
        let h = commands.len().checked_div(n).unwrap_or(0);
        flown.clear();
        for l in 0..h {
            for i in 0..n {
                let v = if l == 0 { state.velocity[i] } else { flown[(l - 1) * n + i] };
                let w = self.respond(&v, self.executed(state, commands, n, l, i));
                flown.push(w);
            }
        }
    }

    /// The chain rule of the module docs: with `grad_flown` = ∂J/∂w (the layout of
    /// [`Self::rollout`]), writes ∂J/∂u into `grad_commands` (same length as `commands`; the
    /// commands executed past the horizon get 0). `flown` must be the rollout of `commands`
    /// from `state`.
    pub fn chain(
        &self,
        state: &ActuatorState,
        commands: &[Vector3<f64>],
        flown: &[Vector3<f64>],
        grad_flown: &[Vector3<f64>],
        grad_commands: &mut [Vector3<f64>],
    ) {
        let n = state.velocity.len();
        let h = commands.len().checked_div(n).unwrap_or(0);
        assert!(flown.len() == h * n && grad_flown.len() == h * n && grad_commands.len() == h * n);
        grad_commands.fill(Vector3::zeros());
        let first_order = self.dynamics == QuadrotorDynamics::FirstOrder;
        for i in 0..n {
            // μ_{l+1} carried backwards; S_{l+1} of the step after.
            let mut mu_next = Vector3::zeros();
            let mut s_next = Matrix3::identity();
            for l in (0..h).rev() {
                let g = grad_flown[l * n + i];
                let (mu, dc) = if first_order {
                    let mu = g + (Matrix3::identity() - s_next * self.alpha) * mu_next;
                    let v = if l == 0 { state.velocity[i] } else { flown[(l - 1) * n + i] };
                    let d = (self.executed(state, commands, n, l, i) - v) * self.alpha;
                    let s = saturate_jacobian(&d, self.reach);
                    s_next = s;
                    (mu, s * mu * self.alpha)
                } else {
                    (g, g)
                };
                mu_next = mu;
                if l >= self.latency {
                    grad_commands[(l - self.latency) * n + i] = dc;
                }
            }
        }
    }

    /// β(s): from speed `speed` with every later command 0, the quadrotor stops `β·s` metres
    /// ahead along its velocity (the module docs). 0 for the velocity model.
    pub fn braking_factor(&self, speed: f64) -> f64 {
        if self.dynamics == QuadrotorDynamics::Velocity || speed <= 0.0 {
            return 0.0;
        }
        // Clipped steps (α s > r) first, each taking r off the speed; then the geometric
        // decay s_{j+1} = (1 − α) s_j, whose remaining distance is Δt s (1 − α)/α.
        let mut s = speed;
        let mut distance = 0.0;
        let mut steps = 0;
        while self.alpha * s > self.reach && steps < 1_000_000 {
            s -= self.reach;
            distance += s * self.dt;
            steps += 1;
        }
        distance += self.dt * s * (1.0 - self.alpha) / self.alpha;
        distance / speed
    }
}

/// sat(d, r) = d · min(1, r/‖d‖).
pub fn saturate(d: &Vector3<f64>, r: f64) -> Vector3<f64> {
    let norm = d.norm();
    if norm > r { d * (r / norm) } else { *d }
}

/// ∂sat/∂d: I inside the bound, (r/‖d‖)(I − d̂ d̂ᵀ) outside.
pub fn saturate_jacobian(d: &Vector3<f64>, r: f64) -> Matrix3<f64> {
    let norm = d.norm();
    if norm > r {
        let u = d / norm;
        (Matrix3::identity() - u * u.transpose()) * (r / norm)
    } else {
        Matrix3::identity()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::QuadrotorDynamics;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn lagging(latency: usize) -> Actuation {
        let mut s = Scenario::default();
        s.quadrotor.dynamics = QuadrotorDynamics::FirstOrder;
        s.quadrotor.latency_steps = latency;
        Actuation::from_scenario(&s)
    }

    #[test]
    fn the_paper_model_passes_commands_on() {
        let a = Actuation::from_scenario(&Scenario::default());
        assert!(a.is_immediate());
        let mut state = a.at_rest(2);
        let u = vec![Vector3::new(0.3, -0.2, 0.1), Vector3::new(-1.0, 1.0, 0.0)];
        assert_eq!(a.step(&mut state, &u), u);
        let mut flown = Vec::new();
        a.rollout(&state, &u, &mut flown);
        assert_eq!(flown, u);
    }

    #[test]
    fn latency_delays_every_command_by_whole_steps() {
        let mut s = Scenario::default();
        s.quadrotor.latency_steps = 2;
        let a = Actuation::from_scenario(&s);
        let mut state = a.at_rest(1);
        let sent: Vec<Vector3<f64>> = (1..=5).map(|k| Vector3::new(0.1 * k as f64, 0.0, 0.0)).collect();
        let flown: Vec<Vector3<f64>> = sent.iter().map(|u| a.step(&mut state, std::slice::from_ref(u))[0]).collect();
        assert_eq!(flown[0], Vector3::zeros());
        assert_eq!(flown[1], Vector3::zeros());
        assert_eq!(&flown[2..], &sent[..3]);
    }

    #[test]
    fn first_order_response_follows_the_exponential_inside_the_bound() {
        // A small step command: α(c − v) never exceeds r, so v_k = c (1 − (1 − α)^k) exactly
        // (the continuous response 1 − exp(−kΔt/τ) sampled at the steps).
        let a = lagging(0);
        let c = Vector3::new(0.05, 0.0, -0.02);
        let mut state = a.at_rest(1);
        for k in 1..=20 {
            let v = a.step(&mut state, &[c])[0];
            let expect = c * (1.0 - (-(k as f64) * 0.1 / 0.3).exp());
            assert!((v - expect).norm() < 1e-15, "step {k}: {v} vs {expect}");
        }
    }

    #[test]
    fn first_order_acceleration_is_bounded_and_reaches_the_command() {
        let a = lagging(0);
        let c = Vector3::new(1.0, -1.0, 0.5);
        let mut state = a.at_rest(1);
        let mut v = Vector3::zeros();
        let mut clipped = 0;
        for _ in 0..200 {
            let w = a.step(&mut state, &[c])[0];
            let dv = (w - v).norm();
            assert!(dv <= a.reach * (1.0 + 1e-12), "change {dv} above a_max·Δt {}", a.reach);
            if dv > a.reach * (1.0 - 1e-12) {
                clipped += 1;
            }
            // Towards the command along a straight line: v stays parallel to c.
            assert!(w.cross(&c).norm() < 1e-12);
            v = w;
        }
        // ‖c‖ = 1.5 m/s, α = 1 − e^(−1/3) = 0.2835, r = 0.2 m/s: clipped while α(1.5 − s) > r,
        // i.e. from the speeds 0, 0.2, 0.4 and 0.6 (at 0.8, α·0.7 = 0.198 < r): four steps.
        assert_eq!(clipped, 4, "the full-speed command is clipped for its first steps");
        assert!((v - c).norm() < 1e-9, "reaches the command: {v}");
    }

    #[test]
    fn chain_rule_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for latency in [0, 1, 2] {
            for dynamics in [QuadrotorDynamics::Velocity, QuadrotorDynamics::FirstOrder] {
                let mut a = lagging(latency);
                a.dynamics = dynamics;
                let (n, h) = (2, 4);
                let mut state = a.at_rest(n);
                let mut rand3 =
                    |s: f64| Vector3::new(rng.random_range(-s..s), rng.random_range(-s..s), rng.random_range(-s..s));
                state.velocity = (0..n).map(|_| rand3(0.8)).collect();
                for q in state.queue.iter_mut() {
                    *q = (0..n).map(|_| rand3(1.0)).collect();
                }
                // Large commands (clipped) and small ones (inside the bound) both.
                let commands: Vec<Vector3<f64>> =
                    (0..h * n).map(|k| rand3(if k % 2 == 0 { 1.0 } else { 0.05 })).collect();
                let weights: Vec<Vector3<f64>> = (0..h * n).map(|_| rand3(1.0)).collect();
                let j = |u: &[Vector3<f64>]| {
                    let mut w = Vec::new();
                    a.rollout(&state, u, &mut w);
                    // A nonlinear J of the flown velocities: Σ weight·w + ‖w‖²/2.
                    w.iter().zip(&weights).map(|(w, c)| c.dot(w) + 0.5 * w.norm_squared()).sum::<f64>()
                };
                let mut flown = Vec::new();
                a.rollout(&state, &commands, &mut flown);
                let grad_flown: Vec<Vector3<f64>> = flown.iter().zip(&weights).map(|(w, c)| c + w).collect();
                let mut grad = vec![Vector3::zeros(); h * n];
                a.chain(&state, &commands, &flown, &grad_flown, &mut grad);
                let eps = 1e-6;
                let mut nonzero = 0;
                for k in 0..h * n {
                    for c in 0..3 {
                        let mut up = commands.clone();
                        up[k][c] += eps;
                        let mut down = commands.clone();
                        down[k][c] -= eps;
                        let fd = (j(&up) - j(&down)) / (2.0 * eps);
                        assert!(
                            (fd - grad[k][c]).abs() < 1e-7,
                            "{dynamics:?} L = {latency}, command {k} axis {c}: {} vs fd {fd}",
                            grad[k][c]
                        );
                        nonzero += usize::from(grad[k][c] != 0.0);
                    }
                }
                // The commands executed within the horizon (h − L steps of them) all matter.
                assert_eq!(nonzero, 3 * n * (h - latency), "{dynamics:?} L = {latency}");
            }
        }
    }

    #[test]
    fn braking_factor_is_the_simulated_stopping_distance() {
        let a = lagging(0);
        for speed in [0.01, 0.1, 0.5, 1.0, 1.7] {
            let v = Vector3::new(speed, 0.0, 0.0);
            let mut state = ActuatorState { velocity: vec![v], queue: VecDeque::new() };
            let mut distance = 0.0;
            for _ in 0..2000 {
                distance += a.step(&mut state, &[Vector3::zeros()])[0].x * a.dt;
            }
            let beta = a.braking_factor(speed);
            assert!((beta * speed - distance).abs() < 1e-9, "speed {speed}: {} vs {distance}", beta * speed);
        }
        assert_eq!(Actuation::from_scenario(&Scenario::default()).braking_factor(1.0), 0.0);
    }
}
