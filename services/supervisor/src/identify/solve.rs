//! One stage's least-squares fit (crate `levenberg-marquardt`, MINPACK's trust-region LM) with
//! a forward-difference Jacobian, its columns in parallel; and the parameters' standard
//! deviations at the optimum from a linearised jackknife over the segments.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use polyknee_common::profile::Profile;
use rayon::prelude::*;

use super::model::Simulator;
use super::params::{Param, Stage};

/// Step of the forward differences in the search's coordinates (0.1 % of a log parameter).
const FD_STEP: f64 = 1.0e-3;
/// LM's patience: at most this many residual evaluations per parameter and one.
const PATIENCE: usize = 60;
/// The global search's box in the search's coordinates (e^±4 of a log parameter).
const GLOBAL_BOX: f64 = 4.0;
/// The global search's initial step.
const GLOBAL_STEP: f64 = 1.0;
/// The global search's seed (the same recording, the same result).
const GLOBAL_SEED: u64 = 1;

/// What the fit is told as it goes: evaluations so far and the best cost.
pub type Progress<'a> = &'a (dyn Fn(usize, f64) + Sync);

/// A stage's problem: the free parameters (each with its start value) on `base`.
pub struct Fit<'a> {
    sim: &'a Simulator<'a>,
    base: Profile,
    free: Vec<(&'static Param, f64)>,
    stage: Stage,
    breakaway_ratio: f64,
    theta: DVector<f64>,
    best: Mutex<(f64, DVector<f64>)>,
    last: Mutex<Option<(DVector<f64>, DVector<f64>)>>,
    evaluations: AtomicUsize,
    stop: &'a (dyn Fn() -> bool + Sync),
    progress: Progress<'a>,
}

/// The result of a fit.
#[derive(Debug, Clone)]
pub struct Solved {
    /// The best coordinates.
    pub theta: Vec<f64>,
    /// Sum of squared scaled residuals there.
    pub cost: f64,
    /// Residual evaluations (Jacobian columns included).
    pub evaluations: usize,
    /// LM's termination, as text.
    pub termination: String,
    /// `stop()` ended it.
    pub stopped: bool,
}

impl<'a> Fit<'a> {
    /// A fit of `free` (parameter, start value) of `stage` on `base`.
    pub fn new(
        sim: &'a Simulator<'a>,
        base: Profile,
        free: Vec<(&'static Param, f64)>,
        stage: Stage,
        breakaway_ratio: f64,
        stop: &'a (dyn Fn() -> bool + Sync),
        progress: Progress<'a>,
    ) -> Self {
        let theta = DVector::zeros(free.len());
        Self {
            sim,
            base,
            stage,
            breakaway_ratio,
            best: Mutex::new((f64::INFINITY, theta.clone())),
            theta,
            free,
            last: Mutex::new(None),
            evaluations: AtomicUsize::new(0),
            stop,
            progress,
        }
    }

    /// The profile at coordinates `theta`.
    pub fn profile_at(&self, theta: &[f64]) -> Profile {
        let mut p = self.base.clone();
        for ((param, start), t) in self.free.iter().zip(theta) {
            param.set(&mut p, param.value(*start, *t), self.breakaway_ratio);
        }
        p
    }

    /// The values at `theta`.
    pub fn values_at(&self, theta: &[f64]) -> Vec<f64> {
        self.free
            .iter()
            .zip(theta)
            .map(|((p, s), t)| p.value(*s, *t))
            .collect()
    }

    /// d value/dθ at `theta`, per parameter.
    pub fn slopes_at(&self, theta: &[f64]) -> Vec<f64> {
        self.free
            .iter()
            .zip(theta)
            .map(|((p, s), t)| p.slope(*s, *t))
            .collect()
    }

    /// The residuals at `theta`, per segment.
    pub fn per_segment(&self, theta: &[f64]) -> Option<Vec<Vec<f64>>> {
        let p = self.profile_at(theta);
        let r = match self.stage {
            Stage::Motor => Some(self.sim.motor(&p)),
            Stage::Plant => self.sim.plant(&p),
        }?;
        r.iter().flatten().all(|v| v.is_finite()).then_some(r)
    }

    fn flat(&self, theta: &DVector<f64>) -> Option<DVector<f64>> {
        let r = self.per_segment(theta.as_slice())?;
        let v = DVector::from_iterator(r.iter().map(Vec::len).sum(), r.into_iter().flatten());
        let n = self.evaluations.fetch_add(1, Ordering::Relaxed) + 1;
        let cost = v.norm_squared();
        let best = {
            let mut b = self.best.lock().ok()?;
            if cost < b.0 {
                *b = (cost, theta.clone());
            }
            b.0
        };
        (self.progress)(n, best);
        Some(v)
    }

    /// The Jacobian at `theta` by forward differences (columns in parallel), with the
    /// residuals there.
    pub fn jacobian_at(&self, theta: &DVector<f64>) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let r0 = self.flat(theta)?;
        let cols: Option<Vec<DVector<f64>>> = (0..theta.len())
            .into_par_iter()
            .map(|j| {
                let mut t = theta.clone();
                t[j] += FD_STEP;
                self.flat(&t).map(|r| (r - &r0) / FD_STEP)
            })
            .collect();
        let cols = cols?;
        if cols.iter().any(|c| c.len() != r0.len()) {
            return None;
        }
        Some((DMatrix::from_columns(&cols), r0))
    }

    /// The cost (sum of squared scaled residuals) at `theta`, each coordinate kept within
    /// ±`GLOBAL_BOX` (infinite where the plant cannot be built).
    fn cost_at(&self, theta: &[f64]) -> f64 {
        let t = DVector::from_iterator(
            theta.len(),
            theta.iter().map(|v| v.clamp(-GLOBAL_BOX, GLOBAL_BOX)),
        );
        self.flat(&t).map_or(f64::INFINITY, |r| r.norm_squared())
    }

    /// A global search first (CMA-ES, crate `cmaes`, seeded, `budget` evaluations, a
    /// generation's candidates in parallel): LM from the prior can stop in a valley of the
    /// friction–air–load trade-off (a reversal's torque spike), the search finds the basin.
    /// Returns the best coordinates.
    pub fn global(&self, budget: usize) -> Vec<f64> {
        let n = self.free.len();
        let objective = |x: &cmaes::DVector<f64>| self.cost_at(x.as_slice());
        let Ok(mut cma) = cmaes::CMAESOptions::new(vec![0.0; n], GLOBAL_STEP)
            .seed(GLOBAL_SEED)
            .max_function_evals(budget)
            .build(objective)
        else {
            return vec![0.0; n];
        };
        loop {
            let done = cma.next_parallel();
            if done.is_some() || (self.stop)() {
                break;
            }
        }
        cma.overall_best_individual()
            .map(|b| {
                b.point
                    .iter()
                    .map(|v| v.clamp(-GLOBAL_BOX, GLOBAL_BOX))
                    .collect()
            })
            .unwrap_or_else(|| vec![0.0; n])
    }

    /// Runs LM from θ = 0.
    pub fn solve(self) -> Solved {
        let n = self.free.len();
        self.solve_from(vec![0.0; n])
    }

    /// Runs LM from `theta0`.
    pub fn solve_from(mut self, theta0: Vec<f64>) -> Solved {
        if self.free.is_empty() {
            return Solved {
                theta: Vec::new(),
                cost: 0.0,
                evaluations: 0,
                termination: "no free parameter".into(),
                stopped: false,
            };
        }
        self.theta = DVector::from_vec(theta0);
        let (fit, report) = LevenbergMarquardt::new()
            .with_patience(PATIENCE)
            .with_ftol(1e-6)
            .with_xtol(1e-5)
            .minimize(self);
        let stopped = (fit.stop)();
        let (cost, theta) = fit
            .best
            .lock()
            .map(|b| (b.0, b.1.iter().copied().collect()))
            .unwrap_or((f64::NAN, Vec::new()));
        Solved {
            theta,
            cost,
            evaluations: fit.evaluations.load(Ordering::Relaxed),
            termination: format!("{:?}", report.termination),
            stopped,
        }
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Fit<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.theta.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.theta.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        if (self.stop)() {
            return None;
        }
        let r = self.flat(&self.theta)?;
        if let Ok(mut l) = self.last.lock() {
            *l = Some((self.theta.clone(), r.clone()));
        }
        Some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        if (self.stop)() {
            return None;
        }
        self.jacobian_at(&self.theta).map(|(j, _)| j)
    }
}

/// Relative column norm under which a coordinate counts as unresolved (rounding only).
const UNRESOLVED: f64 = 1e-6;

/// The parameters' spread at an optimum.
#[derive(Debug, Clone, PartialEq)]
pub struct Spread {
    /// Standard deviation of each coordinate (jackknife over segments).
    pub sigma: Vec<f64>,
    /// Norm of each Jacobian column relative to the largest (0: the recording says nothing of
    /// it).
    pub sensitivity: Vec<f64>,
    /// Correlation matrix of the coordinates, row-major.
    pub correlation: Vec<Vec<f64>>,
}

/// The jackknife over segments, linearised at the optimum: leaving segment i out moves the
/// estimate by δᵢ ≈ H⁻¹·Jᵢᵀ·rᵢ (H = JᵀJ, Jᵢ and rᵢ segment i's rows), and
/// var = (S − 1)/S · Σ (δᵢ − δ̄)². Unlike s²·H⁻¹ it does not take the residuals of a segment
/// for independent (they are not: a model error lasts a whole segment).
pub fn spread(j: &DMatrix<f64>, r: &DVector<f64>, lens: &[usize]) -> Spread {
    let n = j.ncols();
    let norms: Vec<f64> = (0..n).map(|c| j.column(c).norm()).collect();
    let top = norms.iter().copied().fold(0.0, f64::max);
    let sensitivity: Vec<f64> = norms
        .iter()
        .map(|v| if top > 0.0 { v / top } else { 0.0 })
        .collect();
    let h = j.transpose() * j;
    let hinv = h
        .clone()
        .pseudo_inverse(1e-12 * h.norm().max(f64::MIN_POSITIVE))
        .unwrap_or_else(|_| DMatrix::zeros(n, n));
    let mut deltas = Vec::with_capacity(lens.len());
    let mut row = 0;
    for &len in lens {
        let ji = j.rows(row, len);
        let ri = r.rows(row, len);
        deltas.push(&hinv * (ji.transpose() * ri));
        row += len;
    }
    let s = deltas.len().max(1) as f64;
    let mean = deltas
        .iter()
        .fold(DVector::zeros(n), |a: DVector<f64>, d| a + d)
        / s;
    let mut cov = DMatrix::zeros(n, n);
    for d in &deltas {
        let e = d - &mean;
        cov += &e * e.transpose();
    }
    cov *= (s - 1.0) / s;
    // a column the pseudo-inverse cut (no information in the recording) has no finite spread
    let sigma: Vec<f64> = (0..n)
        .map(|i| {
            if sensitivity[i] < UNRESOLVED {
                f64::INFINITY
            } else {
                cov[(i, i)].max(0.0).sqrt()
            }
        })
        .collect();
    let correlation = (0..n)
        .map(|a| {
            (0..n)
                .map(|b| {
                    let d = sigma[a] * sigma[b];
                    if d > 0.0 && d.is_finite() {
                        cov[(a, b)] / d
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    Spread {
        sigma,
        sensitivity,
        correlation,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_jackknife_of_a_straight_line_fit_matches_its_hand_computed_spread() {
        // y = a·x on two segments of two points; residual r = a·x − y at a = 0, the optimum
        // of y = (1, 2 | 1, 3) at x = (1, 2 | 1, 2): a = Σxy/Σx² = (1+4+1+6)/10 = 1.2
        let x = [1.0, 2.0, 1.0, 2.0];
        let y = [1.0, 2.0, 1.0, 3.0];
        let a = 1.2;
        let j = DMatrix::from_column_slice(4, 1, &x);
        let r = DVector::from_iterator(4, x.iter().zip(&y).map(|(x, y)| a * x - y));
        let s = spread(&j, &r, &[2, 2]);
        // r = (0.2, 0.4 | 0.2, −0.6), H = Σx² = 10: δ₁ = (0.2 + 0.8)/10 = 0.1,
        // δ₂ = (0.2 − 1.2)/10 = −0.1; mean 0, var = (2 − 1)/2 · (0.01 + 0.01) = 0.01
        assert!((s.sigma[0] - 0.1).abs() < 1e-12, "{:?}", s.sigma);
        assert_eq!(s.sensitivity, vec![1.0]);
    }

    #[test]
    fn a_column_of_zeros_has_no_sensitivity_and_no_spread() {
        let j = DMatrix::from_column_slice(4, 2, &[1.0, 2.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0]);
        let r = DVector::from_column_slice(&[0.1, -0.1, 0.2, -0.1]);
        let s = spread(&j, &r, &[2, 2]);
        assert_eq!(s.sensitivity[1], 0.0);
        assert_eq!(s.sigma[1], f64::INFINITY);
        assert!(s.sigma[0].is_finite());
    }
}
