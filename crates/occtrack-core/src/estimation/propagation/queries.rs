//! The signed-distance queries of a forward pass and the records they leave for the adjoint:
//! one per (step, pair) considered, on several threads for large teams, each computed alone and
//! applied in pair order (so the result does not depend on the threads).

use super::*;

#[derive(Debug, Clone, Copy)]
pub(super) struct Record {
    pub(super) step: usize,
    pub(super) pair: Pair,
    /// The pair's index in [`super::BeliefPropagator::pairs`].
    pub(super) index: usize,
    pub(super) w: f64,
    pub(super) dw_dd: f64,
    pub(super) dw_dsd: f64,
    /// ∂d/∂(observed point); ∂d/∂(camera) is its negative. With a pixel model (whose distance
    /// enters through its information block A(Δ), not through w) Δ = observed − camera itself,
    /// where the adjoint evaluates ∂A/∂Δ (kept here so that the record does not grow).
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

/// The queries of the current forward pass and the evaluators that run them.
#[derive(Debug, Clone, Default)]
pub(super) struct QueryPool {
    /// The outcome of every (step, considered pair), step-major.
    pub(super) outcomes: Vec<Outcome>,
    /// Scratch evaluators of the other threads.
    pub(super) workers: Vec<Visibility>,
    /// The measurements of the current step, waiting for its update.
    pub(super) pending: Vec<Pending>,
    /// The live queries' outcomes of a pass with frozen pairs, before they are scattered.
    pub(super) scratch: Vec<Outcome>,
}

/// Everything one signed-distance query of a forward pass reads, shared by the threads.
struct QueryContext<'a> {
    layout: &'a crate::model::StateLayout,
    cameras: &'a [Vector3<f64>],
    pairs: &'a [Pair],
    active: Option<&'a [usize]>,
    mask: Option<&'a [bool]>,
    pair_slopes: Option<&'a [f64]>,
    options: &'a PropagationOptions,
    noise: crate::model::NoiseModel,
    sensor: crate::model::SensorModel,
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
        // A target is detected with probability p_D when it is available (1 for quadrotors).
        let detect = if matches!(pair.observed, Entity::Target(_)) { self.options.detection_probability } else { 1.0 };
        let ratio = footprint.map_or(1.0, |(ln_ratio, _)| ln_ratio.exp()) * detect;
        delta *= ratio;
        let d = rel.norm();
        // A pixel model's information is δ²·A(Δ) (MODEL.md §3.1, A applied in the update); the
        // position model's δ²/r·I₃.
        let pixel = !self.sensor.is_position();
        let r = if pixel { 1.0 } else { self.noise.variance(d) };
        let w = delta * delta / r;
        let mut rec = Record {
            step: k + 1,
            pair,
            index: pi,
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
            // (A pixel model's distance enters through A, in the adjoint.)
            if !pixel {
                rec.dw_dd = -delta * delta * self.noise.variance_derivative(d) / (r * r);
            }
            rec.dw_dsd = 2.0 * delta * ddelta / r;
            rec.dd_dobs = if pixel {
                rel
            } else if d > 0.0 {
                rel / d
            } else {
                Vector3::zeros()
            };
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
    /// Fills `outcomes` with the signed-distance queries of steps 1…h (step-major), on
    /// `options.threads` threads when there are at least [`PARALLEL_MIN_QUERIES`].
    pub(super) fn run_queries(&mut self, h: usize, considered: usize, prune_logit: f64, record: bool) {
        let items = h * considered;
        // Frozen pairs (MODEL.md §13.8) keep their outcomes in the buffer: only the live ones
        // are queried again.
        let frozen = self.frozen.as_ref().filter(|f| f.fits(h, considered) && self.queries.outcomes.len() == items);
        if frozen.is_none() {
            self.queries.outcomes.clear();
            self.queries.outcomes.resize(items, Outcome::Masked);
        }
        let ctx = QueryContext {
            layout: &self.model.layout,
            cameras: self.model.measurement.cameras(),
            pairs: &self.selection.pairs,
            active: self.selection.active.as_deref(),
            mask: self.selection.mask.as_deref(),
            pair_slopes: self.selection.pair_slopes.as_deref(),
            options: &self.options,
            noise: self.model.measurement.noise,
            sensor: self.model.measurement.sensor,
            means: &self.rollout.means,
            bodies: &self.rollout.bodies,
            considered,
            prune_logit,
            record,
        };
        // (Asking rayon for its pool size starts the pool: only for large problems.)
        let queried = frozen.map_or(items, |f| f.live_items().len());
        let threads = match self.options.threads {
            _ if queried < PARALLEL_MIN_QUERIES => 1,
            0 => rayon::current_num_threads(),
            t => t,
        };
        if let Some(f) = frozen {
            let live = f.live_items();
            if threads <= 1 {
                for &item in live {
                    self.queries.outcomes[item] = ctx.run(&mut self.visibility, item);
                }
                return;
            }
            use rayon::prelude::*;
            while self.queries.workers.len() < threads {
                self.queries.workers.push(self.visibility.clone());
            }
            let scratch = &mut self.queries.scratch;
            scratch.clear();
            scratch.resize(live.len(), Outcome::Masked);
            let chunk = live.len().div_ceil(threads);
            scratch.par_chunks_mut(chunk).zip(self.queries.workers.par_iter_mut()).enumerate().for_each(
                |(c, (out, vis))| {
                    for (j, o) in out.iter_mut().enumerate() {
                        *o = ctx.run(vis, live[c * chunk + j]);
                    }
                },
            );
            for (&item, o) in live.iter().zip(scratch.iter()) {
                self.queries.outcomes[item] = *o;
            }
            return;
        }
        if threads <= 1 {
            for (item, o) in self.queries.outcomes.iter_mut().enumerate() {
                *o = ctx.run(&mut self.visibility, item);
            }
            return;
        }
        use rayon::prelude::*;
        while self.queries.workers.len() < threads {
            self.queries.workers.push(self.visibility.clone());
        }
        let chunk = items.div_ceil(threads);
        self.queries.outcomes.par_chunks_mut(chunk).zip(self.queries.workers.par_iter_mut()).enumerate().for_each(
            |(c, (out, vis))| {
                for (j, o) in out.iter_mut().enumerate() {
                    *o = ctx.run(vis, c * chunk + j);
                }
            },
        );
    }
}
