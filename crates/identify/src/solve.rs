//! Weighted, robust Levenberg–Marquardt identification of the minimal identifiable set.
//!
//! Cost: `Σ_i ρ(‖r_i‖)` over poses, `r_i` the whitened 6-DOF (or 3-DOF) residual and `ρ` Huber's
//! loss with threshold `c·k_dof` (`k_dof` the 99 % point of the χ distribution with the pose's
//! degrees of freedom, `c ≥ 1` a robust scale from the median residual so that a mis-stated noise
//! figure does not turn every pose into an outlier). Poses whose residual stays beyond the
//! 1 − 10⁻⁶ point after the robust fit are outliers: named and excluded, then the fit is repeated.
//! The 1σ of every estimate comes from `(Jᵀ W J)⁻¹` with the a priori noise (and the a posteriori
//! variance factor is reported beside it).

use crate::analysis;
use crate::design::Design;
use crate::metrics::PerAxis;
use faer::prelude::Solve;
use faer::{Mat, Side};
use nalgebra::{Matrix3, Vector3};
use truepose_model::params::active_params;
use truepose_model::{ErrorParams, Kinematics, Measurement, NominalFrames, Pose};

/// √(χ²₆ 0.99), √(χ²₃ 0.99): Huber threshold per pose (in σ).
const HUBER_K: [f64; 2] = [4.100_230_9, 3.368_214_2];
/// √(χ²₆ 1−10⁻⁶), √(χ²₃ 1−10⁻⁶): outlier threshold per pose (in σ).
const OUTLIER_K: [f64; 2] = [6.185_332_4, 5.537_585_2];
/// Medians of χ²₆ and χ²₃: the robust scale compares the median residual with them.
const CHI2_MEDIAN: [f64; 2] = [5.348_120_6, 2.365_973_9];
/// LM stops when the largest scaled step falls below this (scaled units are ≤ 1σ each).
const STEP_TOL: f64 = 1e-9;
/// … or the relative cost decrease (achieved or predicted) falls below this.
const COST_TOL: f64 = 1e-12;

fn kind(dof: usize) -> usize {
    if dof == 6 { 0 } else { 1 }
}

pub use crate::problem::{
    BaseSource, Convergence, Estimate, FitSummary, Identification, IdentifyError, Options, Outlier, PoseResidual,
    Problem,
};

/// Nominal `tracker_from_base` from the data when the cell does not give one.
fn resolve_base<const N: usize>(problem: &Problem<'_, N>) -> Result<(Pose, BaseSource), IdentifyError> {
    if let Some(p) = problem.cell.tracker_from_base() {
        return Ok((p, BaseSource::Cell));
    }
    let nominal = Kinematics::<N>::new(
        problem.robot,
        &NominalFrames::from_cell(problem.cell, Pose::identity()),
        &ErrorParams::zeros(N),
    )?;
    if let Some(m) = problem.data.iter().find(|m| m.rotation.is_some()) {
        let meas = Pose::from_parts(m.position.into(), m.rotation.unwrap_or_else(nalgebra::Rotation3::identity));
        return Ok((nominal.estimate_tracker_from_base(&m.q, &meas), BaseSource::FirstMeasurement));
    }
    // Kabsch: measured = R · predicted_in_base + t.
    let pred: Vec<Vector3<f64>> =
        problem.data.iter().map(|m| nominal.tracker_from_marker(&m.q).translation.vector).collect();
    let meas: Vec<Vector3<f64>> = problem.data.iter().map(|m| m.position).collect();
    if pred.len() < 3 {
        return Err(IdentifyError::Base("a point fit needs at least 3 positions".into()));
    }
    let n = pred.len() as f64;
    let cp = pred.iter().sum::<Vector3<f64>>() / n;
    let cm = meas.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (p, m) in pred.iter().zip(&meas) {
        h += (p - cp) * (m - cm).transpose();
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(IdentifyError::Base("SVD of the point cross-covariance failed".into()));
    };
    if svd.singular_values[1] < 1e-6 * svd.singular_values[0].max(1e-300) {
        return Err(IdentifyError::Base("the positions are (nearly) collinear".into()));
    }
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let t = cm - r * cp;
    Ok((Pose::from_parts(t.into(), nalgebra::Rotation3::from_matrix_unchecked(r)), BaseSource::PointFit))
}

struct Fitter<'a, const N: usize> {
    design: Design<'a, N>,
    cols: Vec<usize>,
    /// 1 / column norm (scaled coordinates: x_s = D · x).
    inv_d: Vec<f64>,
    robust: bool,
    max_iterations: usize,
}

struct FitOutcome {
    x: Vec<f64>,
    iterations: usize,
    convergence: Convergence,
    cost: f64,
}

impl<const N: usize> Fitter<'_, N> {
    fn errors(&self, xs: &[f64]) -> ErrorParams {
        let mut e = ErrorParams::zeros(N);
        for ((&c, &v), &s) in self.cols.iter().zip(xs).zip(&self.inv_d) {
            e.as_mut_slice()[c] = v * s;
        }
        e
    }

    /// Whitened residual norm and degrees of freedom of every pose at `model`.
    fn norms(&self, model: &Kinematics<N>, out: &mut Vec<(f64, usize)>) {
        self.design.residual_norms(model, out);
    }

    /// Per-pose Huber weights and the total cost from residual norms; `mask[i]` false excludes pose i.
    fn weights(&self, norms: &[(f64, usize)], scale: f64, mask: &[bool], w: &mut Vec<f64>) -> f64 {
        w.clear();
        let mut cost = 0.0;
        for (&(e, dof), &keep) in norms.iter().zip(mask) {
            if !keep {
                w.push(0.0);
                continue;
            }
            let k = scale * HUBER_K[kind(dof)];
            if !self.robust || e <= k {
                w.push(1.0);
                cost += 0.5 * e * e;
            } else {
                w.push(k / e);
                cost += k * e - 0.5 * k * k;
            }
        }
        cost
    }

    fn lm(&self, x0: &[f64], scale: f64, mask: &[bool]) -> Result<FitOutcome, IdentifyError> {
        let nc = self.cols.len();
        let mut x = x0.to_vec();
        let mut w = Vec::new();
        let mut norms = Vec::new();
        let mut model = self.design.model(&self.errors(&x))?;
        self.norms(&model, &mut norms);
        let mut cost = self.weights(&norms, scale, mask, &mut w);
        let mut lambda = 1e-6;
        let mut w_trial = Vec::new();
        for it in 1..=self.max_iterations {
            let (g, rhs) = self.design.normal_equations(&model, &self.cols, &self.inv_d, &w);
            let mut accepted = false;
            for _ in 0..40 {
                let damped =
                    Mat::<f64>::from_fn(
                        nc,
                        nc,
                        |i, j| if i == j { g[(i, i)] * (1.0 + lambda) + 1e-12 } else { g[(i, j)] },
                    );
                let Ok(llt) = damped.llt(Side::Lower) else {
                    lambda = (lambda * 10.0).max(1e-9);
                    continue;
                };
                let mut step = rhs.clone();
                llt.solve_in_place(step.as_mut());
                // Converged when the step or the decrease the quadratic model predicts is below
                // what rounding can resolve: trying it would only bounce off the cost's noise.
                let max_step = (0..nc).map(|i| step[(i, 0)].abs()).fold(0.0, f64::max);
                let gd: f64 = (0..nc).map(|i| step[(i, 0)] * rhs[(i, 0)]).sum();
                let dgd: f64 =
                    (0..nc).map(|i| (0..nc).map(|j| step[(i, 0)] * g[(i, j)] * step[(j, 0)]).sum::<f64>()).sum();
                let predicted = gd - 0.5 * dgd;
                if max_step < STEP_TOL {
                    return Ok(FitOutcome { x, iterations: it, convergence: Convergence::Step, cost });
                }
                if predicted <= COST_TOL * cost {
                    return Ok(FitOutcome { x, iterations: it, convergence: Convergence::Cost, cost });
                }
                let trial: Vec<f64> = (0..nc).map(|i| x[i] + step[(i, 0)]).collect();
                let trial_model = self.design.model(&self.errors(&trial))?;
                self.norms(&trial_model, &mut norms);
                let trial_cost = self.weights(&norms, scale, mask, &mut w_trial);
                if trial_cost.is_finite() && trial_cost <= cost {
                    let decrease = (cost - trial_cost) / cost.max(1e-300);
                    x = trial;
                    model = trial_model;
                    cost = trial_cost;
                    std::mem::swap(&mut w, &mut w_trial);
                    lambda = (lambda / 3.0).max(1e-12);
                    accepted = true;
                    if max_step < STEP_TOL {
                        return Ok(FitOutcome { x, iterations: it, convergence: Convergence::Step, cost });
                    }
                    if decrease < COST_TOL {
                        return Ok(FitOutcome { x, iterations: it, convergence: Convergence::Cost, cost });
                    }
                    break;
                }
                lambda *= 4.0;
                if lambda > 1e12 {
                    break;
                }
            }
            if !accepted {
                // No step decreases the cost at any damping: a (numerical) minimum.
                return Ok(FitOutcome { x, iterations: it, convergence: Convergence::Cost, cost });
            }
        }
        Err(IdentifyError::NotConverged { iterations: self.max_iterations, cost })
    }

    /// Robust scale: √(median(e²/median χ²)) over included poses, at least 1.
    fn robust_scale(norms: &[(f64, usize)], mask: &[bool]) -> f64 {
        let mut v: Vec<f64> =
            norms.iter().zip(mask).filter(|(_, k)| **k).map(|(&(e, dof), _)| e * e / CHI2_MEDIAN[kind(dof)]).collect();
        if v.is_empty() {
            return 1.0;
        }
        let mid = v.len() / 2;
        let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
        m.sqrt().max(1.0)
    }
}

/// Identifies the error parameters from `problem.data`.
pub fn identify<const N: usize>(
    problem: &Problem<'_, N>,
    options: &Options,
) -> Result<Identification<N>, IdentifyError> {
    if problem.data.is_empty() {
        return Err(IdentifyError::NoData);
    }
    for (i, m) in problem.data.iter().enumerate() {
        let finite = m.q.iter().all(|v| v.is_finite())
            && m.position.iter().all(|v| v.is_finite())
            && m.rotation.is_none_or(|r| r.matrix().iter().all(|v| v.is_finite()));
        if !finite {
            return Err(IdentifyError::NonFinite { index: i });
        }
    }
    let (base, base_source) = resolve_base(problem)?;
    let frames = NominalFrames::from_cell(problem.cell, base);
    let noise = problem.cell.tracker;
    let design = Design {
        robot: problem.robot,
        frames,
        data: problem.data,
        inv_sigma_p: 1.0 / noise.position_sigma_mm,
        inv_sigma_r: 1.0 / noise.orientation_sigma_deg.to_radians(),
    };
    let candidates = options.parameters.clone().unwrap_or_else(|| active_params(problem.robot));
    let cols_all: Vec<usize> = candidates.iter().filter_map(|p| p.index(N)).collect();
    let full_pose = problem.data.iter().any(|m| m.rotation.is_some());
    let equations: usize = problem.data.iter().map(|m| m.equations()).sum();
    let identifiable = analysis::model_rank(&design, &cols_all, full_pose).map_err(IdentifyError::Numerical)?;
    if equations <= identifiable {
        let per = if full_pose { 6 } else { 3 };
        return Err(IdentifyError::NotEnoughPoses {
            poses: problem.data.len(),
            equations,
            identifiable,
            needed: identifiable / per + 1,
        });
    }
    let (analysis, norms) = analysis::analyse(&design, &candidates, identifiable).map_err(IdentifyError::Numerical)?;

    // Column scaling of the estimated set: its whitened column norms at nominal.
    let cols: Vec<usize> = analysis.estimated.iter().filter_map(|p| p.index(N)).collect();
    let nominal = design.model(&ErrorParams::zeros(N))?;
    let all = vec![true; problem.data.len()];
    let inv_d: Vec<f64> = norms.iter().map(|n| 1.0 / n).collect();
    let fitter = Fitter { design, cols, inv_d, robust: options.robust, max_iterations: options.max_iterations };

    let mut w = Vec::new();
    let mut norms = Vec::new();
    fitter.norms(&nominal, &mut norms);
    let initial_cost = fitter.weights(&norms, f64::INFINITY, &all, &mut w);
    let mut mask = all.clone();
    let mut x = vec![0.0; fitter.cols.len()];
    let mut scale = if options.robust { Fitter::<N>::robust_scale(&norms, &mask) } else { 1.0 };
    let (mut iterations, mut rounds) = (0, 0);
    let mut outcome;
    loop {
        outcome = fitter.lm(&x, scale, &mask)?;
        iterations += outcome.iterations;
        rounds += 1;
        x = outcome.x.clone();
        if !options.robust || rounds >= 8 {
            break;
        }
        let model = fitter.design.model(&fitter.errors(&x))?;
        fitter.norms(&model, &mut norms);
        let new_scale = Fitter::<N>::robust_scale(&norms, &mask);
        let scale_settled = (new_scale - scale).abs() <= 0.05 * scale;
        scale = new_scale;
        if !scale_settled {
            continue;
        }
        if !options.exclude_outliers {
            break;
        }
        let mut changed = false;
        for (i, &(e, dof)) in norms.iter().enumerate() {
            if mask[i] && e > scale * OUTLIER_K[kind(dof)] {
                mask[i] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        let used: usize = problem.data.iter().zip(&mask).filter(|(_, k)| **k).map(|(m, _)| m.equations()).sum();
        if used <= fitter.cols.len() {
            return Err(IdentifyError::NotEnoughPoses {
                poses: mask.iter().filter(|k| **k).count(),
                equations: used,
                identifiable,
                needed: identifiable / if full_pose { 6 } else { 3 } + 1,
            });
        }
    }

    let errors = fitter.errors(&x);
    let model = fitter.design.model(&errors)?;
    // Covariance from the a priori noise, over the inliers, in scaled coordinates.
    let inlier_w: Vec<f64> = mask.iter().map(|k| if *k { 1.0 } else { 0.0 }).collect();
    let (g, _) = fitter.design.normal_equations(&model, &fitter.cols, &fitter.inv_d, &inlier_w);
    let nc = fitter.cols.len();
    let llt = g
        .llt(Side::Lower)
        .map_err(|e| IdentifyError::Numerical(format!("normal matrix not positive definite: {e:?}")))?;
    let mut cov_s = Mat::<f64>::identity(nc, nc);
    llt.solve_in_place(cov_s.as_mut());
    let mut covariance = vec![0.0; nc * nc];
    for i in 0..nc {
        for j in 0..nc {
            covariance[i * nc + j] = cov_s[(i, j)] * fitter.inv_d[i] * fitter.inv_d[j];
        }
    }
    let estimates: Vec<Estimate> = analysis
        .estimated
        .iter()
        .enumerate()
        .map(|(i, &id)| Estimate { id, value: x[i] * fitter.inv_d[i], sigma: covariance[i * nc + i].sqrt() })
        .collect();

    // Statistics.
    let inliers: Vec<Measurement<N>> = problem.data.iter().zip(&mask).filter(|(_, k)| **k).map(|(m, _)| *m).collect();
    let used_eq: usize = inliers.iter().map(|m| m.equations()).sum();
    let (mut ss, mut sp2, mut sr2, mut nr, mut maxp) = (0.0, 0.0, 0.0, 0usize, 0.0f64);
    for m in &inliers {
        let (r, dof) = fitter.design.residual(&model, m);
        ss += r.norm_squared();
        let p = Vector3::new(r[0], r[1], r[2]) * noise.position_sigma_mm;
        sp2 += p.norm_squared();
        maxp = maxp.max(p.norm());
        if dof == 6 {
            sr2 += (Vector3::new(r[3], r[4], r[5]) * noise.orientation_sigma_deg).norm_squared();
            nr += 1;
        }
    }
    let outliers: Vec<Outlier> = problem
        .data
        .iter()
        .enumerate()
        .filter(|(i, _)| !mask[*i])
        .map(|(index, m)| {
            let (r, dof) = fitter.design.residual(&model, m);
            Outlier {
                index,
                norm_sigma: r.norm(),
                position_error_mm: Vector3::new(r[0], r[1], r[2]).norm() * noise.position_sigma_mm,
                orientation_error_deg: (dof == 6)
                    .then(|| Vector3::new(r[3], r[4], r[5]).norm() * noise.orientation_sigma_deg),
            }
        })
        .collect();
    let fit = FitSummary {
        iterations,
        rounds,
        convergence: outcome.convergence,
        initial_cost,
        final_cost: outcome.cost,
        robust_scale: scale,
        variance_factor: ss / (used_eq.saturating_sub(nc)).max(1) as f64,
        equations: used_eq,
        poses_used: inliers.len(),
        outliers,
        rms_position_mm: (sp2 / inliers.len().max(1) as f64).sqrt(),
        rms_orientation_deg: (nr > 0).then(|| (sr2 / nr as f64).sqrt()),
        max_position_mm: maxp,
        before: PerAxis::against_measurements(&nominal, &inliers),
        after: PerAxis::against_measurements(&model, &inliers),
        per_pose: problem
            .data
            .iter()
            .zip(&mask)
            .map(|(m, inlier)| {
                let err = |k: &Kinematics<N>| {
                    let pred = k.tracker_from_marker(&m.q);
                    let meas = Pose::from_parts(m.position.into(), m.rotation.unwrap_or(pred.rotation));
                    let e = truepose_model::pose::pose_error(&meas, &pred);
                    (Vector3::new(e[0], e[1], e[2]).norm(), Vector3::new(e[3], e[4], e[5]).norm().to_degrees())
                };
                let (b, bd) = err(&nominal);
                let (a, ad) = err(&model);
                let full = m.rotation.is_some();
                PoseResidual {
                    before_mm: b,
                    after_mm: a,
                    before_deg: full.then_some(bd),
                    after_deg: full.then_some(ad),
                    outlier: !inlier,
                }
            })
            .collect(),
    };
    Ok(Identification { frames, base_source, errors, estimates, covariance, analysis, fit })
}
