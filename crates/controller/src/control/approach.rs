//! The consistent approach of static goals: every goal reached by the same final move from a via
//! point, each joint's side fixed by the target, so a joint's lost motion is taken up alike at
//! every target and every round (see `Config::approach_rad`).

use super::{Controller, MAX_APPROACH_RAD, Phase};
use nalgebra::{SVector, Vector3};

impl Controller<'_> {
    /// Sets the goal for the solved joints `goal`: a via point first when the approach applies
    /// (`q_final` then holds `goal`).
    pub(super) fn approach(&mut self, goal: SVector<f64, 6>) {
        let a = self.cfg.approach_rad;
        if self.phase != Phase::Tracking && a > 0.0 && a <= MAX_APPROACH_RAD {
            // A consistent approach: first to a via point `a` off the goal on every joint, then
            // the same final move into it. Each joint's side is fixed by the target: the pattern
            // that moves the solver's point least (of 32; kept over a target's rounds), so
            // the detour is small and a target is approached the same way from wherever the robot
            // comes. A joint whose via point would leave its limits goes straight.
            if self.approach_for != Some(self.index) {
                self.approach_signs = self.least_detour(&goal);
                self.approach_for = Some(self.index);
            }
            let via = SVector::<f64, 6>::from_fn(|j, _| {
                let side = if self.approach_signs >> j & 1 == 1 { -1.0 } else { 1.0 };
                let v = goal[j] - side * a;
                if v >= self.limits[j].0 && v <= self.limits[j].1 { v } else { goal[j] }
            });
            self.q_final = Some(goal);
            self.q_goal = via;
        }
    }

    /// The approach sides (bit j set: joint j comes from above) whose via point moves the solver's
    /// point least at `q` (allocation-free: 32 sums of six Jacobian columns). A pattern and its
    /// mirror move the point equally, so joint 1 (whose column is never small at a tool away
    /// from the base's axis) always comes from below: rounding never picks one on one visit and
    /// the mirror on the next.
    fn least_detour(&self, q: &SVector<f64, 6>) -> u32 {
        let (_, jac) = self.solver.model().jacobian_joints(self.solver.point(), q);
        let mut best = (f64::INFINITY, 0u32);
        for m in (0..64u32).step_by(2) {
            let mut d = Vector3::zeros();
            for j in 0..6 {
                let side = if m >> j & 1 == 1 { -1.0 } else { 1.0 };
                d += jac.fixed_view::<3, 1>(0, j) * side;
            }
            let n = d.norm();
            if n < best.0 {
                best = (n, m);
            }
        }
        best.1
    }
}
