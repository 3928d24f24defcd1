//! The projected-Newton box QP against clarabel (an independent interior-point solver) on
//! random strictly convex problems.
#![allow(non_snake_case)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use nalgebra::{DMatrix, DVector};
use occtrack_planning::boxqp::{BoxQp, BoxQpStatus};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn clarabel_box_qp(b: &DMatrix<f64>, q: &DVector<f64>, lo: &DVector<f64>, hi: &DVector<f64>) -> DVector<f64> {
    let n = q.len();
    // Upper triangle of P, as clarabel expects.
    let rows: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| if j >= i { b[(i, j)] } else { 0.0 }).collect()).collect();
    let P = CscMatrix::from(&rows);
    // x ≤ hi and −x ≤ −lo.
    let mut a = vec![vec![0.0; n]; 2 * n];
    let mut rhs = vec![0.0; 2 * n];
    for i in 0..n {
        a[i][i] = 1.0;
        rhs[i] = hi[i];
        a[n + i][i] = -1.0;
        rhs[n + i] = -lo[i];
    }
    let A = CscMatrix::from(&a);
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&P, q.as_slice(), &A, &rhs, &[NonnegativeConeT(2 * n)], settings).unwrap();
    solver.solve();
    assert!(matches!(solver.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved));
    DVector::from_vec(solver.solution.x.clone())
}

#[test]
fn agrees_with_clarabel_on_random_problems() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut active_total = 0;
    for case in 0..200 {
        let n = 1 + case % 30;
        let l = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
        // Condition numbers up to ~1e4, like BFGS matrices.
        let d = DMatrix::from_diagonal(&DVector::from_fn(n, |_, _| 10f64.powf(rng.random_range(-2.0..2.0))));
        let b = &l * &d * l.transpose() + DMatrix::identity(n, n) * 1e-3;
        let q = DVector::from_fn(n, |_, _| rng.random_range(-10.0..10.0));
        let lo = DVector::from_fn(n, |_, _| rng.random_range(-1.0..0.0));
        let hi = DVector::from_fn(n, |i, _| lo[i] + rng.random_range(0.01..2.0));
        let mut x = DVector::zeros(n);
        let mut qp = BoxQp::new(n);
        let (status, _) = qp.solve(&b, &q, &lo, &hi, &mut x);
        assert_eq!(status, BoxQpStatus::Converged, "case {case}");
        let reference = clarabel_box_qp(&b, &q, &lo, &hi);
        let value = |x: &DVector<f64>| 0.5 * x.dot(&(&b * x)) + q.dot(x);
        // Same optimal value (to clarabel's accuracy) and the same point (strict convexity).
        assert!(value(&x) <= value(&reference) + 1e-8 * value(&reference).abs().max(1.0), "case {case}");
        assert!((&x - &reference).amax() < 1e-5, "case {case}: {x} vs {reference}");
        for i in 0..n {
            assert!(x[i] >= lo[i] && x[i] <= hi[i]);
        }
        active_total += (0..n).filter(|&i| x[i] == lo[i] || x[i] == hi[i]).count();
    }
    assert!(active_total > 500, "bounds must be active in many cases ({active_total})");
}

#[test]
fn unconstrained_minimum_inside_the_box_is_the_newton_point() {
    let b = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
    let q = DVector::from_vec(vec![-1.0, -0.5]);
    let mut x = DVector::zeros(2);
    BoxQp::new(2).solve(&b, &q, &DVector::repeat(2, -10.0), &DVector::repeat(2, 10.0), &mut x);
    let exact = b.clone().lu().solve(&(-&q)).unwrap();
    assert!((x - exact).amax() < 1e-12);
}
