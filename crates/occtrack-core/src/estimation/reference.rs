//! The reference trace tr_ref of the scale-free cost (docs/MODEL.md §11.2).
//!
//! tr_ref is the steady-state trace of the target block that the filter's own target model
//! would settle at if one perfectly localized observer measured the target's position every
//! step with the noise of distance d_ref = `planner.reference_distance`, r = σ₀²(1 + k² d_ref⁴).
//! The two axes are independent constant-velocity models (state [p, v], F = [[1, Δt], [0, 1]],
//! Q = σ_a² g gᵀ with g = [Δt²/2, Δt], H = [1, 0]); the steady state is found by iterating
//! the Riccati recursion from the initial target covariance. It is a property of the scenario
//! (noise model, target model, time step), not of any run, so the cost's weights mean the same
//! whether errors are millimetres or decimetres.
//!
//! With σ_a = 0 there is no steady state (the variance decays like 1/k); the recursion then
//! stops after [`MAX_RICCATI_STEPS`] steps, which still gives a positive, finite reference.

use nalgebra::{Matrix2, Vector2};

use crate::settings::{Scenario, TargetBlock};

/// Most Riccati steps of the reference computation.
pub const MAX_RICCATI_STEPS: usize = 100_000;

/// The steady-state updated covariance [[P_pp, P_pv], [P_pv, P_vv]] of one axis of the
/// constant-velocity model measured with position variance `r` every step `dt`, starting the
/// recursion from diag(`p0`, `v0`).
pub fn steady_state_axis_covariance(dt: f64, sigma_a: f64, r: f64, p0: f64, v0: f64) -> Matrix2<f64> {
    let f = Matrix2::new(1.0, dt, 0.0, 1.0);
    let g = Vector2::new(0.5 * dt * dt, dt);
    let q = g * g.transpose() * (sigma_a * sigma_a);
    let mut p = Matrix2::new(p0, 0.0, 0.0, v0);
    for _ in 0..MAX_RICCATI_STEPS {
        let prior = f * p * f.transpose() + q;
        let s = prior[(0, 0)] + r;
        let k = prior.column(0) / s;
        // Joseph form with H = [1, 0].
        let i_kh = Matrix2::new(1.0 - k[0], 0.0, -k[1], 1.0);
        let next = i_kh * prior * i_kh.transpose() + k * k.transpose() * r;
        let change = (next - p).abs().max();
        p = next;
        if change <= 1e-15 * p.abs().max() {
            break;
        }
    }
    p
}

/// tr_ref of `scenario` for its `planner.target_block`.
pub fn reference_target_trace(scenario: &Scenario) -> f64 {
    let s = &scenario.sensor;
    let d = scenario.planner.reference_distance;
    let r = s.sigma0 * s.sigma0 * (1.0 + s.noise_k * s.noise_k * d.powi(4));
    let t = &scenario.target;
    let p = steady_state_axis_covariance(
        scenario.world.dt,
        t.sigma_a,
        r,
        t.position_std * t.position_std,
        t.velocity_std * t.velocity_std,
    );
    match scenario.planner.target_block {
        TargetBlock::Full => 2.0 * (p[(0, 0)] + p[(1, 1)]),
        TargetBlock::Position => 2.0 * p[(0, 0)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_alpha_beta_filter_closed_form() {
        // Kalata's steady state of the discrete white-noise-acceleration model (Bar-Shalom, Li,
        // Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001,
        // §6.5.3, DOI 10.1002/0471221279): tracking index λ = σ_a Δt²/σ_r,
        // α = −(λ² + 8λ − (λ + 4)√(λ² + 8λ))/8, β = (λ² + 4λ − λ√(λ² + 8λ))/4,
        // P_pp = α σ_r², P_pv = β σ_r²/Δt, P_vv = β(α − β/2)/(1 − α) · σ_r²/Δt².
        for (dt, sigma_a, r) in [(0.1, 1.0, 0.0104), (0.1, 0.1, 0.0004), (0.05, 3.0, 0.01), (1.0, 0.2, 1.0)] {
            let sr = f64::sqrt(r);
            let l = sigma_a * dt * dt / sr;
            let root = (l * l + 8.0 * l).sqrt();
            let alpha = -(l * l + 8.0 * l - (l + 4.0) * root) / 8.0;
            let beta = (l * l + 4.0 * l - l * root) / 4.0;
            let p = steady_state_axis_covariance(dt, sigma_a, r, 0.01, 0.01);
            let expected = [alpha * r, beta * r / dt, beta * (alpha - beta / 2.0) / (1.0 - alpha) * r / (dt * dt)];
            for (got, want) in [p[(0, 0)], p[(0, 1)], p[(1, 1)]].iter().zip(expected) {
                assert!((got - want).abs() <= 1e-9 * want.abs(), "dt {dt} σ_a {sigma_a} r {r}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn reference_grows_with_noise_and_is_positive_without_target_noise() {
        let mut s = Scenario::default();
        let base = reference_target_trace(&s);
        s.sensor.sigma0 *= 10.0;
        assert!(reference_target_trace(&s) > base);
        s.target.sigma_a = 0.0;
        let still = reference_target_trace(&s);
        assert!(still.is_finite() && still > 0.0, "{still}");
    }
}
