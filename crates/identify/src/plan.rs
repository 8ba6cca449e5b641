//! Pose planning: which configurations to measure so that the identification is well posed.
//!
//! Every candidate configuration contributes a block `B_i` (6 × p for full-pose data, 3 × p for
//! points) to the identification Jacobian of the minimal identifiable set at the nominal model,
//! whitened by the tracker's 1σ and column-scaled by the pool's RMS column norms (so millimetre
//! and radian parameters compare). A design `S` has the information matrix `M = Σ_{i∈S} B_iᵀB_i`
//! with singular values `σ_1 ≥ … ≥ σ_p` of its Jacobian, and the usual observability indices
//! (Sun & Hollerbach 2008; Joubair & Bonev 2013):
//!
//! - O1 = (σ_1 ⋯ σ_p)^{1/p} / √m, the D-optimal index (m = equations);
//! - O3 = σ_p, the smallest singular value;
//! - O4 = σ_p² / σ_1, the noise amplification index.
//!
//! The choice is a DETMAX exchange (Mitchell 1974): a greedy sequential D-optimal start, then
//! repeatedly add the candidate with the largest gain and remove the member with the smallest
//! loss until no exchange improves the design. For O1 the gains are the exact rank-6 updates
//! `log det(I + B_j M⁻¹ B_jᵀ)`; for O3 and O4 the D-optimal design is refined by exchanges on a
//! shortlist ranked by that gain, each scored by the true index.

use crate::analysis;
use crate::design::Design;
mod linalg;
use self::linalg::{add_outer, argmax, log_det_update, to_rows, trace_update};
use faer::prelude::Solve;
use faer::{Mat, Side};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};
use truepose_model::params::{ParamId, active_params};
use truepose_model::{
    CellDescription, ErrorParams, Kinematics, Measurement, NominalFrames, ParamJacobian, RobotDescription,
};

/// The index a plan maximises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Criterion {
    /// D-optimal: the geometric mean of the singular values.
    O1,
    /// The smallest singular value.
    O3,
    /// The noise amplification index σ_min² / σ_max.
    O4,
    /// I-optimal: the smallest mean predicted position variance over the candidate pool
    /// (`trace(M⁻¹ W)`, `W` the pool's mean position information) — the criterion that targets
    /// the held-out accuracy itself.
    Prediction,
}

impl Criterion {
    /// `o1`, `o3`, `o4`.
    pub fn name(self) -> &'static str {
        match self {
            Self::O1 => "o1",
            Self::O3 => "o3",
            Self::O4 => "o4",
            Self::Prediction => "prediction",
        }
    }
}

/// How good a set of poses is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignQuality {
    /// O1 (dimensionless, on the scaled Jacobian).
    pub o1: f64,
    /// O3.
    pub o3: f64,
    /// O4.
    pub o4: f64,
    /// Condition number σ_max / σ_min of the scaled Jacobian (∞ when rank-deficient).
    pub condition_number: f64,
    /// Mean predicted 1σ position error over the candidate pool (mm), from the estimation alone
    /// (∞ when rank-deficient).
    pub mean_position_sigma_mm: f64,
    /// Predicted 1σ of every estimated parameter (internal units: mm or rad), in the order of
    /// [`Planner::estimated`]; ∞ where the set does not determine it.
    pub sigma: Vec<f64>,
}

/// Why planning failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The pool is smaller than the count asked for.
    #[error("the candidate pool holds {pool} configurations; {count} were asked for")]
    PoolTooSmall {
        /// Candidates.
        pool: usize,
        /// Poses asked for.
        count: usize,
    },
    /// The count cannot determine the identifiable parameters.
    #[error(
        "{count} poses give {equations} equations for {parameters} identifiable parameters: at least {needed} poses"
    )]
    TooFewPoses {
        /// Poses asked for.
        count: usize,
        /// Equations they give.
        equations: usize,
        /// Identifiable parameters.
        parameters: usize,
        /// Smallest count that can work.
        needed: usize,
    },
    /// The tracker's noise figures are not positive.
    #[error("the cell's tracker noise figures must be positive (they weight position against orientation)")]
    Noise,
    /// A numerical step failed.
    #[error("{0}")]
    Numerical(String),
}

/// The blocks of every candidate, ready for exchanges.
#[derive(Debug, Clone)]
pub struct Planner {
    estimated: Vec<ParamId>,
    rows: usize,
    p: usize,
    /// `blocks[i]`: rows × p, row-major, scaled.
    blocks: Vec<f64>,
    /// Column scale: scaled = whitened / scale.
    scale: Vec<f64>,
    pool: usize,
    /// Mean position information of the pool, `W = (1/n) Σ P_iᵀ P_i` (scaled columns).
    w: Mat<f64>,
    /// The tracker's position 1σ (mm): whitened position rows times this are mm.
    sigma_p: f64,
}

/// What a plan chose.
#[derive(Debug, Clone, PartialEq)]
pub struct PosePlan {
    /// Indices into the pool, in the order they were chosen.
    pub chosen: Vec<usize>,
    /// Quality of the chosen set.
    pub quality: DesignQuality,
    /// Exchanges made after the greedy start.
    pub exchanges: usize,
}

impl Planner {
    /// Builds the blocks of `pool` for the robot's parameter set at the nominal model; `full_pose`
    /// says whether the tracker measures orientation.
    pub fn new<const N: usize>(
        robot: &RobotDescription,
        cell: &CellDescription,
        frames: NominalFrames,
        pool: &[SVector<f64, N>],
        full_pose: bool,
    ) -> Result<Self, PlanError> {
        let noise = cell.tracker;
        if !(noise.position_sigma_mm > 0.0 && noise.orientation_sigma_deg > 0.0) {
            return Err(PlanError::Noise);
        }
        if pool.is_empty() {
            return Err(PlanError::PoolTooSmall { pool: 0, count: 1 });
        }
        let nominal = Kinematics::<N>::new(robot, &frames, &ErrorParams::zeros(N))
            .map_err(|e| PlanError::Numerical(e.to_string()))?;
        // The identifiable set of this pool: the analysis on synthetic, exact measurements.
        let data: Vec<Measurement<N>> = pool
            .iter()
            .map(|q| {
                let t = nominal.tracker_from_marker(q);
                if full_pose { Measurement::pose(*q, &t) } else { Measurement::position(*q, t.translation.vector) }
            })
            .collect();
        let design = Design {
            robot,
            frames,
            data: &data,
            inv_sigma_p: 1.0 / noise.position_sigma_mm,
            inv_sigma_r: 1.0 / noise.orientation_sigma_deg.to_radians(),
        };
        let candidates = active_params(robot);
        let cols: Vec<usize> = candidates.iter().filter_map(|p| p.index(N)).collect();
        let rank = analysis::model_rank(&design, &cols, full_pose).map_err(PlanError::Numerical)?;
        let (analysis, _) = analysis::analyse(&design, &candidates, rank).map_err(PlanError::Numerical)?;
        let estimated = analysis.estimated;
        let idx: Vec<usize> = estimated.iter().filter_map(|p| p.index(N)).collect();
        let (rows, p) = (if full_pose { 6 } else { 3 }, idx.len());
        let mut blocks = vec![0.0; pool.len() * rows * p];
        let mut ws = ParamJacobian::new(N);
        for (i, q) in pool.iter().enumerate() {
            nominal.jacobian_params(q, &mut ws);
            let b = &mut blocks[i * rows * p..(i + 1) * rows * p];
            for (c, &k) in idx.iter().enumerate() {
                let col = &ws.cols[k];
                for r in 0..rows {
                    let w = if r < 3 { design.inv_sigma_p } else { design.inv_sigma_r };
                    b[r * p + c] = col[r] * w;
                }
            }
        }
        let mut scale = vec![0.0; p];
        for b in blocks.chunks(rows * p) {
            for r in 0..rows {
                for c in 0..p {
                    scale[c] += b[r * p + c] * b[r * p + c];
                }
            }
        }
        for s in &mut scale {
            *s = (*s / pool.len() as f64).sqrt().max(f64::MIN_POSITIVE);
        }
        for b in blocks.chunks_mut(rows * p) {
            for r in 0..rows {
                for c in 0..p {
                    b[r * p + c] /= scale[c];
                }
            }
        }
        let mut w = Mat::<f64>::zeros(p, p);
        for b in blocks.chunks(rows * p) {
            add_outer(&mut w, &b[..3 * p], 3, p, 1.0 / pool.len() as f64);
        }
        Ok(Self { estimated, rows, p, blocks, scale, pool: pool.len(), w, sigma_p: noise.position_sigma_mm })
    }

    /// The parameters a calibration from these candidates estimates (the minimal set).
    pub fn estimated(&self) -> &[ParamId] {
        &self.estimated
    }

    /// Candidates in the pool.
    pub fn pool(&self) -> usize {
        self.pool
    }

    fn block(&self, i: usize) -> &[f64] {
        &self.blocks[i * self.rows * self.p..(i + 1) * self.rows * self.p]
    }

    fn information(&self, set: &[usize]) -> Mat<f64> {
        let p = self.p;
        let mut m = Mat::<f64>::zeros(p, p);
        for &i in set {
            add_outer(&mut m, self.block(i), self.rows, p, 1.0);
        }
        m
    }

    /// The quality of a set of pool indices.
    pub fn quality(&self, set: &[usize]) -> Result<DesignQuality, PlanError> {
        let m = self.information(set);
        let eig = m.self_adjoint_eigenvalues(Side::Lower).map_err(|e| PlanError::Numerical(format!("{e:?}")))?;
        let p = self.p as f64;
        let equations = (set.len() * self.rows) as f64;
        let top = eig.iter().copied().fold(0.0f64, f64::max);
        let floor = top * 1e-14;
        let low = eig.iter().copied().fold(f64::INFINITY, f64::min).max(0.0);
        let singular = !(low > floor);
        let (smin, smax) = (low.sqrt(), top.sqrt());
        let o1 =
            if singular { 0.0 } else { (eig.iter().map(|l| 0.5 * l.ln()).sum::<f64>() / p).exp() / equations.sqrt() };
        let (sigma, mean_position_sigma_mm) = if singular {
            (vec![f64::INFINITY; self.p], f64::INFINITY)
        } else {
            let llt = m.llt(Side::Lower).map_err(|e| PlanError::Numerical(format!("{e:?}")))?;
            let mut inv = Mat::<f64>::identity(self.p, self.p);
            llt.solve_in_place(inv.as_mut());
            let tr: f64 = (0..self.p).map(|i| (0..self.p).map(|j| inv[(i, j)] * self.w[(j, i)]).sum::<f64>()).sum();
            (
                (0..self.p).map(|c| inv[(c, c)].max(0.0).sqrt() / self.scale[c]).collect(),
                tr.max(0.0).sqrt() * self.sigma_p,
            )
        };
        Ok(DesignQuality {
            o1,
            o3: if singular { 0.0 } else { smin },
            o4: if singular { 0.0 } else { smin * smin / smax },
            condition_number: if singular { f64::INFINITY } else { smax / smin },
            mean_position_sigma_mm,
            sigma,
        })
    }

    fn score(&self, set: &[usize], criterion: Criterion) -> f64 {
        match self.quality(set) {
            Ok(q) => match criterion {
                Criterion::O1 => q.o1,
                Criterion::O3 => q.o3,
                Criterion::O4 => q.o4,
                Criterion::Prediction => 1.0 / q.mean_position_sigma_mm,
            },
            Err(_) => 0.0,
        }
    }

    /// Chooses `count` poses of the pool that maximise `criterion`.
    pub fn plan(&self, count: usize, criterion: Criterion) -> Result<PosePlan, PlanError> {
        if count > self.pool {
            return Err(PlanError::PoolTooSmall { pool: self.pool, count });
        }
        if count * self.rows <= self.p {
            return Err(PlanError::TooFewPoses {
                count,
                equations: count * self.rows,
                parameters: self.p,
                needed: self.p / self.rows + 1,
            });
        }
        let (p, rows) = (self.p, self.rows);
        // A small ridge keeps the greedy start's Cholesky defined before M has full rank.
        let ridge = 1e-6;
        let mut m = Mat::<f64>::identity(p, p) * ridge;
        let mut in_set = vec![false; self.pool];
        let mut chosen = Vec::with_capacity(count + 1);
        let mut gains = vec![f64::NEG_INFINITY; self.pool];
        for _ in 0..count {
            self.gains(&m, &in_set, &mut gains)?;
            let j = argmax(&gains).ok_or_else(|| PlanError::Numerical("no candidate adds information".into()))?;
            add_outer(&mut m, self.block(j), rows, p, 1.0);
            in_set[j] = true;
            chosen.push(j);
        }
        // DETMAX: add the best, remove the least useful, while that gains.
        let mut exchanges = 0;
        for _ in 0..4 * count.max(16) {
            self.gains(&m, &in_set, &mut gains)?;
            let Some(j) = argmax(&gains) else { break };
            let add = gains[j];
            add_outer(&mut m, self.block(j), rows, p, 1.0);
            chosen.push(j);
            let l = lower(&m)?;
            let (k, loss) = chosen
                .iter()
                .enumerate()
                .map(|(k, &i)| (k, log_det_update(&l, self.block(i), rows, p, -1.0)))
                .fold((0, f64::NEG_INFINITY), |b, x| if x.1 > b.1 { x } else { b });
            let out = chosen.swap_remove(k);
            add_outer(&mut m, self.block(out), rows, p, -1.0);
            if out == j || !(add + loss > 1e-9) {
                break;
            }
            in_set[j] = true;
            in_set[out] = false;
            exchanges += 1;
        }
        match criterion {
            Criterion::O1 => {}
            Criterion::Prediction => exchanges += self.refine_prediction(&mut chosen, &mut in_set)?,
            _ => exchanges += self.refine(&mut chosen, &mut in_set, criterion)?,
        }
        let quality = self.quality(&chosen)?;
        Ok(PosePlan { chosen, quality, exchanges })
    }

    /// Exchanges scored by the true index, among the candidates with the largest D-gain.
    fn refine(&self, chosen: &mut [usize], in_set: &mut [bool], criterion: Criterion) -> Result<usize, PlanError> {
        const SHORTLIST: usize = 8;
        let mut best = self.score(chosen, criterion);
        let mut gains = vec![f64::NEG_INFINITY; self.pool];
        let mut exchanges = 0;
        for _ in 0..chosen.len() {
            let m = self.information(chosen);
            self.gains(&m, in_set, &mut gains)?;
            let mut order: Vec<usize> = (0..self.pool).filter(|&i| gains[i].is_finite()).collect();
            order.sort_by(|a, b| gains[*b].total_cmp(&gains[*a]));
            let mut improved = None;
            for &j in order.iter().take(SHORTLIST) {
                for k in 0..chosen.len() {
                    let mut trial = chosen.to_vec();
                    trial[k] = j;
                    let s = self.score(&trial, criterion);
                    if s > best * (1.0 + 1e-9) {
                        best = s;
                        improved = Some((k, j));
                    }
                }
            }
            let Some((k, j)) = improved else { break };
            in_set[chosen[k]] = false;
            in_set[j] = true;
            chosen[k] = j;
            exchanges += 1;
        }
        Ok(exchanges)
    }

    /// Exchanges that lower `trace(M⁻¹ W)`, the exact rank-r updates: adding `B` lowers it by
    /// `trace((I + B A Bᵀ)⁻¹ B C Bᵀ)` with `A = M⁻¹`, `C = M⁻¹ W M⁻¹`; removing raises it by
    /// `trace((I − B A Bᵀ)⁻¹ B C Bᵀ)`.
    fn refine_prediction(&self, chosen: &mut [usize], in_set: &mut [bool]) -> Result<usize, PlanError> {
        /// Additions whose best removal is tried in each exchange.
        const SHORTLIST: usize = 16;
        let (p, rows) = (self.p, self.rows);
        let mut exchanges = 0;
        for _ in 0..4 * chosen.len() {
            let m = self.information(chosen);
            let llt = m.llt(Side::Lower).map_err(|e| PlanError::Numerical(format!("{e:?}")))?;
            let mut a = Mat::<f64>::identity(p, p);
            llt.solve_in_place(a.as_mut());
            let c = &a * &self.w * &a;
            let (a, c) = (to_rows(&a), to_rows(&c));
            let gain = |b: &[f64], sign: f64| trace_update(&a, &c, b, rows, p, sign);
            let mut adds: Vec<(usize, f64)> = (0..self.pool)
                .filter(|&i| !in_set[i])
                .map(|i| (i, gain(self.block(i), 1.0)))
                .filter(|(_, g)| g.is_finite())
                .collect();
            adds.sort_by(|x, y| y.1.total_cmp(&x.1));
            // For the best few additions, the best removal after each (the loss against
            // M + B_jᵀB_j): the pair with the largest net decrease is made.
            let mut best: Option<(usize, usize, f64)> = None;
            for &(j, add) in adds.iter().take(SHORTLIST) {
                let mut m2 = m.clone();
                add_outer(&mut m2, self.block(j), rows, p, 1.0);
                let llt = m2.llt(Side::Lower).map_err(|e| PlanError::Numerical(format!("{e:?}")))?;
                let mut a2 = Mat::<f64>::identity(p, p);
                llt.solve_in_place(a2.as_mut());
                let c2 = &a2 * &self.w * &a2;
                let (a2, c2) = (to_rows(&a2), to_rows(&c2));
                let Some((k, loss)) = chosen
                    .iter()
                    .enumerate()
                    .map(|(k, &i)| (k, trace_update(&a2, &c2, self.block(i), rows, p, -1.0)))
                    .filter(|(_, l)| *l >= 0.0)
                    .min_by(|x, y| x.1.total_cmp(&y.1))
                else {
                    continue;
                };
                let net = add - loss;
                if net > 1e-12 * add.abs().max(f64::MIN_POSITIVE) && best.is_none_or(|b| net > b.2) {
                    best = Some((j, k, net));
                }
            }
            let Some((j, k, _)) = best else { break };
            in_set[chosen[k]] = false;
            in_set[j] = true;
            chosen[k] = j;
            exchanges += 1;
        }
        Ok(exchanges)
    }

    /// `gains[i] = log det(I + B_i M⁻¹ B_iᵀ)` for candidates not in the set (−∞ for members).
    fn gains(&self, m: &Mat<f64>, in_set: &[bool], gains: &mut [f64]) -> Result<(), PlanError> {
        let l = lower(m)?;
        for (i, g) in gains.iter_mut().enumerate() {
            *g = if in_set[i] { f64::NEG_INFINITY } else { log_det_update(&l, self.block(i), self.rows, self.p, 1.0) };
        }
        Ok(())
    }
}

/// The Cholesky factor of `m`, row-major lower triangle.
fn lower(m: &Mat<f64>) -> Result<Vec<f64>, PlanError> {
    let p = m.nrows();
    let llt = m.llt(Side::Lower).map_err(|e| PlanError::Numerical(format!("information matrix: {e:?}")))?;
    let l = llt.L();
    let mut out = vec![0.0; p * p];
    for i in 0..p {
        for j in 0..=i {
            out[i * p + j] = l[(i, j)];
        }
    }
    Ok(out)
}
