//! The signed-distance queries of a forward pass: the records they leave for the adjoint, the
//! pair screening that decides which pairs are queried, and the queries themselves, on several
//! threads for large teams.

use super::*;

#[derive(Debug, Clone, Copy)]
pub(super) struct Record {
    pub(super) step: usize,
    pub(super) pair: Pair,
    pub(super) w: f64,
    pub(super) dw_dd: f64,
    pub(super) dw_dsd: f64,
    /// ∂d/∂(observed point); ∂d/∂(camera) is its negative.
    pub(super) dd_dobs: Vector3<f64>,
    pub(super) sd_grad: SdGradient,
    /// δ and dδ/dsd (for the coverage term of target pairs).
    pub(super) delta: f64,
    pub(super) ddelta: f64,
    /// With footprint-aware availability: ∂δ/∂(observed − camera) and ∂w/∂(observed − camera)
    /// through the footprint factor (besides the paths through sd and d).
    pub(super) ddelta_rel: Vector3<f64>,
    pub(super) dw_drel: Vector3<f64>,
}

/// One measurement of the current step, waiting for the step's update.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pending {
    pub(super) pair: Pair,
    pub(super) w: f64,
    /// Index of its [`Record`] (when recording).
    pub(super) record: usize,
}

/// What the signed-distance query of one (step, pair) found.
// Kept inline in one reused buffer (boxing the large variant would allocate per query).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub(super) enum Outcome {
    /// The pair is masked out (not counted).
    Masked,
    /// Pruned: its δ is below the pruning threshold.
    Pruned { polygon: bool },
    /// A measurement with availability `rec.delta` and weight `rec.w` (applied if w > 0).
    Measured { polygon: bool, visible: bool, rec: Record },
}

/// Everything one signed-distance query of a forward pass reads, shared by the threads.
struct QueryContext<'a> {
    layout: crate::model::StateLayout,
    cameras: &'a [Vector3<f64>],
    pairs: &'a [Pair],
    active: Option<&'a [usize]>,
    mask: Option<&'a [bool]>,
    pair_slopes: Option<&'a [f64]>,
    options: &'a PropagationOptions,
    noise: crate::model::NoiseModel,
    means: &'a [DVector<f64>],
    /// Quadrotor positions of steps 1…h, n per step.
    bodies: &'a [Vector3<f64>],
    considered: usize,
    prune_logit: f64,
    record: bool,
}

impl QueryContext<'_> {
    /// Query `item` = (k, i) ↦ k · considered + i: pair i of the considered ones at step k + 1.
    fn run(&self, vis: &mut Visibility, item: usize) -> Outcome {
        let (k, ai) = (item / self.considered, item % self.considered);
        let pi = self.active.map_or(ai, |a| a[ai]);
        if self.mask.is_some_and(|m| !m[pi]) {
            return Outcome::Masked;
        }
        let n = self.layout.quadrotors();
        let bodies = &self.bodies[k * n..(k + 1) * n];
        let pair = self.pairs[pi];
        let cam = match pair.observer {
            Observer::Camera(c) => self.cameras[c],
            Observer::Quadrotor(i) => bodies[i],
        };
        let obs = self.layout.entity_point(&self.means[k + 1], pair.observed);
        let q = Query {
            camera: cam,
            observed: obs,
            bodies,
            skip: [pair.observer_quadrotor().unwrap_or(NO_OCCLUDER), pair.observed_quadrotor().unwrap_or(NO_OCCLUDER)],
        };
        let npairs = self.pairs.len();
        let slope = match self.pair_slopes {
            None => self.options.slope,
            Some(s) if s.len() == npairs => s[pi],
            Some(s) => s[(k % (s.len() / npairs)) * npairs + pi],
        };
        let prune_sd = self.prune_logit / slope;
        let sd = vis.signed_distance(&q, self.options.occlusion, prune_sd);
        let polygon = sd.path == SdPath::Polygon || sd.path == SdPath::FullyShadowed;
        if sd.path == SdPath::Pruned || sd.value > prune_sd {
            return Outcome::Pruned { polygon };
        }
        let rel = obs - cam;
        let mut delta = smooth_availability(sd.value, slope);
        // δ = σ(−s·sd)·ρ with the footprint factor ρ (MODEL.md §11.6), or ρ = 1.
        let footprint = if k < self.options.footprint_steps {
            footprint_log_ratio(vis.frustum(), rel, slope, self.options.slope)
        } else {
            None
        };
        let ratio = footprint.map_or(1.0, |(ln_ratio, _)| ln_ratio.exp());
        delta *= ratio;
        let d = rel.norm();
        let r = self.noise.variance(d);
        let w = delta * delta / r;
        let mut rec = Record {
            step: k + 1,
            pair,
            w,
            dw_dd: 0.0,
            dw_dsd: 0.0,
            dd_dobs: Vector3::zeros(),
            sd_grad: SdGradient {
                camera: Vector3::zeros(),
                observed: Vector3::zeros(),
                occluders: [(NO_OCCLUDER, Vector3::zeros()); 2],
            },
            delta,
            ddelta: 0.0,
            ddelta_rel: Vector3::zeros(),
            dw_drel: Vector3::zeros(),
        };
        if self.record && w > 0.0 {
            let ddelta = ratio * smooth_availability_derivative(sd.value, slope);
            rec.sd_grad = vis.gradient(&sd, &q);
            rec.dw_dd = -delta * delta * self.noise.variance_derivative(d) / (r * r);
            rec.dw_dsd = 2.0 * delta * ddelta / r;
            rec.dd_dobs = if d > 0.0 { rel / d } else { Vector3::zeros() };
            rec.ddelta = ddelta;
            if let Some((_, g)) = footprint {
                rec.ddelta_rel = g * delta;
                rec.dw_drel = rec.ddelta_rel * (2.0 * delta / r);
            }
        }
        Outcome::Measured { polygon, visible: sd.visible(), rec }
    }
}

impl BeliefPropagator {
    /// Screens the pairs once for the plans from `mean0` over `steps` steps with every control
    /// component in [−`u_max`, `u_max`] (MODEL.md §13.1): keeps a pair only if the lower bound
    /// of its signed distance over everything those controls can reach comes below its pruning
    /// distance at some step. Until the next call (or [`Self::clear_screening`]) the forward
    /// pass considers only the kept pairs; for controls in the box its results are exactly
    /// those of the full pass. Needs the slopes of the plan ([`Self::set_pair_slopes`]) to be
    /// set first. Returns the number of pairs kept. Cost O(n log n + candidates · steps).
    pub fn screen(&mut self, mean0: &DVector<f64>, steps: usize, u_max: f64) -> usize {
        use crate::geometry::screening::{QuadrotorIndex, candidate_radius, signed_distance_lower_bound};
        let layout = self.model.layout;
        let n = layout.quadrotors();
        let cams = self.model.measurement.cameras().to_vec();
        let npairs = self.pairs.len();
        let frustum = *self.visibility.frustum();
        let above = self.visibility.above_camera();
        let prune_logit = signed_distance_for_availability(self.options.prune_delta, 1.0);
        if !(prune_logit.is_finite() && steps > 0) || npairs < SCREENING_MIN_PAIRS {
            // No pruning (prune_delta = 0): every pair can matter. A small team: screening
            // would cost more than the pairs it saves (it changes no result either way).
            self.active = None;
            return npairs;
        }
        let slope = |pi: usize, k: usize| match &self.pair_slopes {
            None => self.options.slope,
            Some(s) if s.len() == npairs => s[pi],
            Some(s) => s[((k - 1) % (s.len() / npairs)) * npairs + pi],
        };
        let min_slope = match &self.pair_slopes {
            None => self.options.slope,
            Some(s) => s.iter().copied().fold(f64::INFINITY, f64::min),
        };
        // The target's predicted points (they do not depend on the controls); the quadrotors
        // stay where they are under zero controls.
        let quads: Vec<Vector3<f64>> = (0..n).map(|i| layout.quad_position(mean0, i)).collect();
        let mut m = mean0.clone();
        let zero = vec![Vector3::zeros(); n];
        let mut target = Vec::with_capacity(steps + 1);
        target.push(layout.entity_point(&m, Entity::Target));
        for _ in 0..steps {
            self.model.dynamics.predict_mean_in_place(&mut m, &zero);
            target.push(layout.entity_point(&m, Entity::Target));
        }
        let rho = |k: usize| k as f64 * self.model.dynamics.dt * u_max * 3f64.sqrt();
        let keeps = |pi: usize, rel: &dyn Fn(usize) -> Vector3<f64>, movers: f64| {
            (1..=steps).any(|k| {
                signed_distance_lower_bound(&frustum, above, rel(k), movers * rho(k)) <= prune_logit / slope(pi, k)
            })
        };
        let mut active = Vec::new();
        for (c, cam) in cams.iter().enumerate() {
            let base = c * (n + 1);
            for (j, q) in quads.iter().enumerate() {
                if keeps(base + j, &|_| q - cam, 1.0) {
                    active.push(base + j);
                }
            }
            if keeps(base + n, &|k| target[k] - cam, 0.0) {
                active.push(base + n);
            }
        }
        let index = QuadrotorIndex::new(&quads);
        let (prune_max, reach) = (prune_logit / min_slope, 2.0 * rho(steps));
        let radius = candidate_radius(&frustum, prune_max, reach);
        // Under the depth rule a point that may be at or above the observer's altitude has only
        // the depth term, whatever its horizontal distance: the altitude band of that case, by
        // binary search. Under the apex rule the radius covers it.
        let band = above == AboveCamera::Depth;
        let mut by_altitude: Vec<(f64, usize)> = quads.iter().enumerate().map(|(j, q)| (q.z, j)).collect();
        by_altitude.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut candidates = std::mem::take(&mut self.candidates);
        for (i, qi) in quads.iter().enumerate() {
            let base = cams.len() * (n + 1) + i * n;
            index.within(*qi, radius, &mut candidates);
            let (lo, hi) = (qi.z - reach, qi.z + prune_max + reach - frustum.near);
            if band && lo <= hi {
                let start = by_altitude.partition_point(|a| a.0 < lo);
                let end = by_altitude.partition_point(|a| a.0 <= hi);
                candidates.extend(by_altitude[start..end].iter().map(|a| a.1));
                candidates.sort_unstable();
                candidates.dedup();
            }
            for &j in candidates.iter().filter(|&&j| j != i) {
                let pi = base + if j < i { j } else { j - 1 };
                if keeps(pi, &|_| quads[j] - qi, 2.0) {
                    active.push(pi);
                }
            }
            if keeps(base + n - 1, &|k| target[k] - qi, 1.0) {
                active.push(base + n - 1);
            }
        }
        self.candidates = candidates;
        let kept = active.len();
        debug_assert!(active.windows(2).all(|w| w[0] < w[1]), "ascending pair order");
        self.active = Some(active);
        kept
    }

    /// Considers every pair again (undoes [`Self::screen`]).
    pub fn clear_screening(&mut self) {
        self.active = None;
    }

    /// Fills `outcomes` with the signed-distance queries of steps 1…h (step-major), on
    /// `options.threads` threads when there are at least [`PARALLEL_MIN_QUERIES`].
    pub(super) fn run_queries(&mut self, h: usize, considered: usize, prune_logit: f64, record: bool) {
        let items = h * considered;
        self.outcomes.clear();
        self.outcomes.resize(items, Outcome::Masked);
        let ctx = QueryContext {
            layout: self.model.layout,
            cameras: self.model.measurement.cameras(),
            pairs: &self.pairs,
            active: self.active.as_deref(),
            mask: self.mask.as_deref(),
            pair_slopes: self.pair_slopes.as_deref(),
            options: &self.options,
            noise: self.model.measurement.noise,
            means: &self.means,
            bodies: &self.bodies,
            considered,
            prune_logit,
            record,
        };
        // (Asking rayon for its pool size starts the pool: only for large problems.)
        let threads = match self.options.threads {
            _ if items < PARALLEL_MIN_QUERIES => 1,
            0 => rayon::current_num_threads(),
            t => t,
        };
        if threads <= 1 {
            for (item, o) in self.outcomes.iter_mut().enumerate() {
                *o = ctx.run(&mut self.visibility, item);
            }
            return;
        }
        use rayon::prelude::*;
        while self.workers.len() < threads {
            self.workers.push(self.visibility.clone());
        }
        let chunk = items.div_ceil(threads);
        self.outcomes.par_chunks_mut(chunk).zip(self.workers.par_iter_mut()).enumerate().for_each(|(c, (out, vis))| {
            for (j, o) in out.iter_mut().enumerate() {
                *o = ctx.run(vis, c * chunk + j);
            }
        });
    }
}
