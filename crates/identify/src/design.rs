//! The stacked, noise-whitened residuals and Jacobian of a dataset (crate-private).
//!
//! Residual of pose i: `r_i = [p_meas − p_pred; log(R_meas · R_predᵀ)]`, whitened by the
//! tracker's 1σ (`r_i / σ`, so every row is dimensionless with unit variance). The Jacobian is
//! that of the *prediction*, `∂f/∂θ = [v; J_r⁻¹(r_rot) · ω]`, so the Gauss–Newton step solves
//! `(Jᵀ W J) δ = Jᵀ W r`. Normal equations are accumulated block by block with faer's matmul.

use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::{Accum, Mat, Par};
use nalgebra::{Vector3, Vector6};
use truepose_model::pose::{pose_error, right_jacobian_inv};
use truepose_model::{
    ErrorParams, Kinematics, KinematicsError, Measurement, NominalFrames, ParamJacobian, Pose, RobotDescription,
};

/// Poses per block of the normal-equation accumulation.
const BLOCK_POSES: usize = 256;
/// Datasets at least this large are split over the cores.
pub(crate) const PARALLEL_MIN_POSES: usize = 1024;

fn threads_for(poses: usize) -> usize {
    if poses < PARALLEL_MIN_POSES {
        return 1;
    }
    std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, 8).min(poses / (PARALLEL_MIN_POSES / 2))
}

#[derive(Clone, Copy)]
pub(crate) struct Design<'a, const N: usize> {
    pub robot: &'a RobotDescription,
    pub frames: NominalFrames,
    pub data: &'a [Measurement<N>],
    /// 1 / σ_position (1/mm).
    pub inv_sigma_p: f64,
    /// 1 / σ_orientation (1/rad).
    pub inv_sigma_r: f64,
}

impl<'a, const N: usize> Design<'a, N> {
    pub fn model(&self, errors: &ErrorParams) -> Result<Kinematics<N>, KinematicsError> {
        Kinematics::new(self.robot, &self.frames, errors)
    }

    /// Whitened residual of one measurement (first `dof` entries used) and its dof.
    pub fn residual(&self, k: &Kinematics<N>, m: &Measurement<N>) -> (Vector6<f64>, usize) {
        let pred = k.tracker_from_marker(&m.q);
        self.whiten(&pred, m)
    }

    fn whiten(&self, pred: &Pose, m: &Measurement<N>) -> (Vector6<f64>, usize) {
        let dp = (m.position - pred.translation.vector) * self.inv_sigma_p;
        match &m.rotation {
            Some(r) => {
                let meas = Pose::from_parts(m.position.into(), *r);
                let e = pose_error(&meas, pred);
                let dr = Vector3::new(e[3], e[4], e[5]) * self.inv_sigma_r;
                (Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z), 6)
            }
            None => (Vector6::new(dp.x, dp.y, dp.z, 0.0, 0.0, 0.0), 3),
        }
    }

    /// Accumulates `G = Σ w_i J_iᵀ J_i` and `g = Σ w_i J_iᵀ r_i` over the columns `cols` (full-
    /// vector indices), each column multiplied by `mult[j]`. Poses with weight 0 are skipped.
    ///
    /// Large datasets are split over the machine's cores (scoped threads, one chunk each); below
    /// [`PARALLEL_MIN_POSES`] the wake-up cost outweighs the gain and one thread does it all.
    pub fn normal_equations(
        &self,
        k: &Kinematics<N>,
        cols: &[usize],
        mult: &[f64],
        weights: &[f64],
    ) -> (Mat<f64>, Mat<f64>) {
        let threads = threads_for(self.data.len());
        if threads == 1 {
            return self.normal_equations_seq(k, cols, mult, weights);
        }
        let chunk = self.data.len().div_ceil(threads);
        let parts: Vec<(Mat<f64>, Mat<f64>)> = std::thread::scope(|s| {
            let handles: Vec<_> = self
                .data
                .chunks(chunk)
                .zip(weights.chunks(chunk))
                .map(|(d, w)| {
                    let part = Design { data: d, ..*self };
                    s.spawn(move || part.normal_equations_seq(k, cols, mult, w))
                })
                .collect();
            // A worker that panicked takes the whole computation with it: never a partial sum.
            handles.into_iter().map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))).collect()
        });
        let mut it = parts.into_iter();
        let (mut g, mut rhs) =
            it.next().unwrap_or_else(|| (Mat::zeros(cols.len(), cols.len()), Mat::zeros(cols.len(), 1)));
        for (g2, r2) in it {
            g += g2;
            rhs += r2;
        }
        (g, rhs)
    }

    /// Whitened residual norm and degrees of freedom of every measurement, in order.
    pub fn residual_norms(&self, k: &Kinematics<N>, out: &mut Vec<(f64, usize)>) {
        out.clear();
        let norm = |m: &Measurement<N>| {
            let (r, dof) = self.residual(k, m);
            (r.norm(), dof)
        };
        let threads = threads_for(self.data.len());
        if threads == 1 {
            out.extend(self.data.iter().map(norm));
            return;
        }
        let chunk = self.data.len().div_ceil(threads);
        std::thread::scope(|s| {
            let handles: Vec<_> =
                self.data.chunks(chunk).map(|d| s.spawn(move || d.iter().map(norm).collect::<Vec<_>>())).collect();
            for h in handles {
                // Residual i must stay pose i: a panicked worker's panic goes on, no gap.
                out.extend(h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
            }
        });
    }

    fn normal_equations_seq(
        &self,
        k: &Kinematics<N>,
        cols: &[usize],
        mult: &[f64],
        weights: &[f64],
    ) -> (Mat<f64>, Mat<f64>) {
        let nc = cols.len();
        let mut g = Mat::<f64>::zeros(nc, nc);
        let mut rhs = Mat::<f64>::zeros(nc, 1);
        let block = 6 * BLOCK_POSES.min(self.data.len().max(1));
        let mut jb = Mat::<f64>::zeros(block, nc);
        let mut rb = Mat::<f64>::zeros(block, 1);
        let mut ws = ParamJacobian::new(N);
        let mut row = 0;
        let flush = |row: usize, jb: &Mat<f64>, rb: &Mat<f64>, g: &mut Mat<f64>, rhs: &mut Mat<f64>| {
            if row == 0 {
                return;
            }
            let j = jb.as_ref().subrows(0, row);
            let r = rb.as_ref().subrows(0, row);
            // Lower triangle only: half the flops of the full product.
            triangular::matmul(
                g.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Add,
                j.transpose(),
                BlockStructure::Rectangular,
                j,
                BlockStructure::Rectangular,
                1.0,
                Par::Seq,
            );
            faer::linalg::matmul::matmul(rhs.as_mut(), Accum::Add, j.transpose(), r, 1.0, Par::Seq);
        };
        for (m, &w) in self.data.iter().zip(weights) {
            if w <= 0.0 {
                continue;
            }
            let pred = k.jacobian_params(&m.q, &mut ws);
            let (r, dof) = self.whiten(&pred, m);
            let sw = w.sqrt();
            let jr_inv = if dof == 6 {
                right_jacobian_inv(&(Vector3::new(r[3], r[4], r[5]) / self.inv_sigma_r))
            } else {
                nalgebra::Matrix3::identity()
            };
            for (c, (&idx, &mu)) in cols.iter().zip(mult).enumerate() {
                let col = &ws.cols[idx];
                let s = sw * mu;
                jb[(row, c)] = col[0] * self.inv_sigma_p * s;
                jb[(row + 1, c)] = col[1] * self.inv_sigma_p * s;
                jb[(row + 2, c)] = col[2] * self.inv_sigma_p * s;
                if dof == 6 {
                    let om = jr_inv * Vector3::new(col[3], col[4], col[5]);
                    jb[(row + 3, c)] = om.x * self.inv_sigma_r * s;
                    jb[(row + 4, c)] = om.y * self.inv_sigma_r * s;
                    jb[(row + 5, c)] = om.z * self.inv_sigma_r * s;
                }
            }
            for i in 0..dof {
                rb[(row + i, 0)] = r[i] * sw;
            }
            row += dof;
            if row + 6 > jb.nrows() {
                flush(row, &jb, &rb, &mut g, &mut rhs);
                row = 0;
            }
        }
        flush(row, &jb, &rb, &mut g, &mut rhs);
        // Mirror the lower triangle: G is exactly symmetric.
        for i in 0..nc {
            for j in 0..i {
                g[(j, i)] = g[(i, j)];
            }
        }
        (g, rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use truepose_model::params::{active_params, param_count};
    use truepose_model::{ErrorParams, builtin};
    use truepose_sim::{NoiseModel, VirtualCell, paper_errors, random_configurations, rng};

    #[test]
    fn parallel_passes_equal_the_sequential_ones() {
        let robot = builtin::ur10();
        let frames = NominalFrames::paper();
        let truth = VirtualCell::<6>::new(&robot, &frames, &paper_errors(6), NoiseModel::PAPER).expect("cell");
        let mut r = rng(9);
        let data: Vec<_> = random_configurations(truth.truth.limits(), 3 * PARALLEL_MIN_POSES, &mut r)
            .iter()
            .map(|q| truth.measure(q, &mut r))
            .collect();
        let design = Design { robot: &robot, frames, data: &data, inv_sigma_p: 10.0, inv_sigma_r: 1000.0 };
        let cols: Vec<usize> = active_params(&robot).iter().filter_map(|p| p.index(6)).collect();
        assert!(cols.iter().all(|c| *c < param_count(6)));
        let mult = vec![0.5; cols.len()];
        let w: Vec<f64> = (0..data.len()).map(|i| if i % 7 == 0 { 0.0 } else { 1.0 }).collect();
        let k = design.model(&ErrorParams::zeros(6)).expect("model");
        let (g_par, r_par) = design.normal_equations(&k, &cols, &mult, &w);
        let (g_seq, r_seq) = design.normal_equations_seq(&k, &cols, &mult, &w);
        let scale = (0..cols.len()).map(|i| g_seq[(i, i)]).fold(0.0, f64::max);
        for i in 0..cols.len() {
            assert!((r_par[(i, 0)] - r_seq[(i, 0)]).abs() <= 1e-9 * scale.sqrt() * (data.len() as f64).sqrt());
            for j in 0..cols.len() {
                assert!((g_par[(i, j)] - g_seq[(i, j)]).abs() <= 1e-12 * scale, "G[{i},{j}]");
            }
        }
        let mut a = Vec::new();
        design.residual_norms(&k, &mut a);
        let b: Vec<(f64, usize)> = data.iter().map(|m| (design.residual(&k, m).0.norm(), 6)).collect();
        assert_eq!(a, b);
    }
}
