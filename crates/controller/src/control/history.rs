//! Joint-state history for matching tracker exposures: a fixed ring (no allocation after
//! construction), interpolated or nearest lookups.

use nalgebra::SVector;

/// Joint-state history kept for matching tracker exposures (1 s at 1 kHz).
pub const HISTORY: usize = 1024;

#[derive(Debug, Clone, Copy)]
pub(super) struct StateRing {
    stamps: [u64; HISTORY],
    q: [SVector<f64, 6>; HISTORY],
    head: usize,
    len: usize,
}

impl StateRing {
    /// An empty history.
    pub(super) fn new() -> Self {
        Self { stamps: [0; HISTORY], q: [SVector::zeros(); HISTORY], head: 0, len: 0 }
    }

    pub(super) fn push(&mut self, t: u64, q: SVector<f64, 6>) {
        self.stamps[self.head] = t;
        self.q[self.head] = q;
        self.head = (self.head + 1) % HISTORY;
        self.len = (self.len + 1).min(HISTORY);
    }

    /// The joints at `t`, interpolated linearly between the states around it; `None` when `t` is
    /// outside the history (older than its oldest entry, or more than `ahead_ns` after the newest).
    pub(super) fn interpolated(&self, t: u64, ahead_ns: u64) -> Option<SVector<f64, 6>> {
        let mut newer: Option<usize> = None;
        for k in 0..self.len {
            let i = (self.head + HISTORY - 1 - k) % HISTORY;
            if self.stamps[i] <= t {
                return Some(match newer {
                    None if t - self.stamps[i] <= ahead_ns => self.q[i],
                    None => return None,
                    Some(j) => {
                        let span = (self.stamps[j] - self.stamps[i]).max(1) as f64;
                        let w = (t - self.stamps[i]) as f64 / span;
                        self.q[i] + (self.q[j] - self.q[i]) * w
                    }
                });
            }
            newer = Some(i);
        }
        None
    }

    /// The state nearest to `t` and its distance in time (ns).
    pub(super) fn at(&self, t: u64) -> Option<(SVector<f64, 6>, u64)> {
        let mut best: Option<(SVector<f64, 6>, u64)> = None;
        for k in 0..self.len {
            let i = (self.head + HISTORY - 1 - k) % HISTORY;
            let d = self.stamps[i].abs_diff(t);
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((self.q[i], d));
            } else if self.stamps[i] < t {
                break; // older entries only get further away
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An exposure between two joint states gets the joints interpolated between them; one
    /// after the newest state gets the newest within `ahead_ns`, none beyond; one before the
    /// history none.
    #[test]
    fn exposures_between_states_are_interpolated() {
        let mut h = StateRing::new();
        let (a, b) = (SVector::<f64, 6>::repeat(1.0), SVector::<f64, 6>::repeat(3.0));
        h.push(1_000_000, a);
        h.push(3_000_000, b);
        let mid = h.interpolated(1_500_000, 0).unwrap();
        assert!((mid - SVector::repeat(1.5)).amax() < 1e-12, "{mid}");
        let exact = h.interpolated(3_000_000, 0).unwrap();
        assert!((exact - b).amax() < 1e-12);
        assert_eq!(h.interpolated(3_500_000, 1_000_000), Some(b));
        assert_eq!(h.interpolated(5_000_000, 1_000_000), None);
        assert_eq!(h.interpolated(500_000, 1_000_000), None);
        assert_eq!(h.at(2_900_000), Some((b, 100_000)));
    }
}
