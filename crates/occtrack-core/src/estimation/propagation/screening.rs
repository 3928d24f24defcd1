//! Pair screening (MODEL.md §13.1) and the pair selection it belongs to: which (observer,
//! observed) pairs a forward pass queries — all of them, a mask (e.g. a level-based sensing
//! topology), or those a screening keeps for every plan within the control bounds — and the
//! sigmoid slope of each.

use super::*;

/// Which pairs a forward pass considers, and with which slopes.
#[derive(Debug, Clone)]
pub(super) struct PairSelection {
    /// Every (observer, observed) pair, in the order of [`all_pairs`].
    pub(super) pairs: Vec<Pair>,
    /// Pairs switched off (`false`), one entry per pair; `None`: all on.
    pub(super) mask: Option<Vec<bool>>,
    /// Per-pair (or per pair and step) slopes; `None`: `options.slope` for all.
    pub(super) pair_slopes: Option<Vec<f64>>,
    /// The pairs kept by the last [`BeliefPropagator::screen`] (ascending), `None`: all.
    pub(super) active: Option<Vec<usize>>,
    /// Scratch of the screening's neighbour search.
    pub(super) candidates: Vec<usize>,
}

impl PairSelection {
    pub(super) fn new(pairs: Vec<Pair>) -> Self {
        Self { pairs, mask: None, pair_slopes: None, active: None, candidates: Vec::new() }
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
        self.frozen = None;
        let layout = &self.model.layout;
        let (n, m) = (layout.quadrotors(), layout.targets());
        let cams = self.model.measurement.cameras().to_vec();
        let npairs = self.selection.pairs.len();
        let frustum = *self.visibility.frustum();
        let above = self.visibility.above_camera();
        let prune_logit = signed_distance_for_availability(self.options.prune_delta, 1.0);
        if !(prune_logit.is_finite() && steps > 0) || npairs < SCREENING_MIN_PAIRS {
            // No pruning (prune_delta = 0): every pair can matter. A small team: screening
            // would cost more than the pairs it saves (it changes no result either way).
            self.selection.active = None;
            return npairs;
        }
        let slope = |pi: usize, k: usize| match &self.selection.pair_slopes {
            None => self.options.slope,
            Some(s) if s.len() == npairs => s[pi],
            Some(s) => s[((k - 1) % (s.len() / npairs)) * npairs + pi],
        };
        let min_slope = match &self.selection.pair_slopes {
            None => self.options.slope,
            Some(s) => s.iter().copied().fold(f64::INFINITY, f64::min),
        };
        // The targets' predicted points (they do not depend on the controls), entry k·m + j;
        // the quadrotors stay where they are under zero controls.
        let quads: Vec<Vector3<f64>> = (0..n).map(|i| layout.quad_position(mean0, i)).collect();
        let mut mean = mean0.clone();
        let zero = vec![Vector3::zeros(); n];
        let mut target = Vec::with_capacity((steps + 1) * m);
        target.extend((0..m).map(|j| layout.entity_point(&mean, Entity::Target(j))));
        for _ in 0..steps {
            self.model.dynamics.predict_mean_in_place(&mut mean, &zero);
            target.extend((0..m).map(|j| layout.entity_point(&mean, Entity::Target(j))));
        }
        let rho = |k: usize| k as f64 * self.model.dynamics.dt * u_max * 3f64.sqrt();
        let keeps = |pi: usize, rel: &dyn Fn(usize) -> Vector3<f64>, movers: f64| {
            (1..=steps).any(|k| {
                signed_distance_lower_bound(&frustum, above, rel(k), movers * rho(k)) <= prune_logit / slope(pi, k)
            })
        };
        let mut active = Vec::new();
        for (c, cam) in cams.iter().enumerate() {
            // The pair order of `all_pairs`: per observer the quadrotors, then the targets.
            let base = c * (n + m);
            for (j, q) in quads.iter().enumerate() {
                if keeps(base + j, &|_| q - cam, 1.0) {
                    active.push(base + j);
                }
            }
            for j in 0..m {
                if keeps(base + n + j, &|k| target[k * m + j] - cam, 0.0) {
                    active.push(base + n + j);
                }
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
        let mut candidates = std::mem::take(&mut self.selection.candidates);
        for (i, qi) in quads.iter().enumerate() {
            let base = cams.len() * (n + m) + i * (n - 1 + m);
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
            for j in 0..m {
                if keeps(base + n - 1 + j, &|k| target[k * m + j] - qi, 1.0) {
                    active.push(base + n - 1 + j);
                }
            }
        }
        self.selection.candidates = candidates;
        let kept = active.len();
        debug_assert!(active.windows(2).all(|w| w[0] < w[1]), "ascending pair order");
        self.selection.active = Some(active);
        kept
    }

    /// Considers every pair again (undoes [`Self::screen`]).
    pub fn clear_screening(&mut self) {
        self.frozen = None;
        self.selection.active = None;
    }
}
