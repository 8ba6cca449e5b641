//! Axis ranges, "nice" tick positions and tick labels. Everything here is total: any finite
//! input gives a finite range with a non-zero span and at most [`MAX_TICKS`] ticks, so that
//! plotters never sees a degenerate or infinite coordinate range.

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};

/// Finite data beyond ± this is drawn at ± this, so that spans and paddings stay finite.
pub(crate) const LIMIT: f64 = 1e300;

/// The most ticks an axis gets, whatever it is asked for.
const MAX_TICKS: usize = 40;

/// A span below this fraction of the values' magnitude is widened (f64 cannot resolve it).
const MIN_RELATIVE_SPAN: f64 = 1e-9;

/// A finite value clamped to ±[`LIMIT`]; `None` for NaN and infinities.
pub(crate) fn usable(v: f64) -> Option<f64> {
    v.is_finite().then(|| v.clamp(-LIMIT, LIMIT))
}

/// The smallest and largest of the usable values, if there is one.
pub(crate) fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values.into_iter().filter_map(usable).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// `lo..hi` widened to a span that f64 resolves (a single value gets ±5 %, zero gets ±1).
pub(crate) fn widen(lo: f64, hi: f64) -> (f64, f64) {
    let magnitude = lo.abs().max(hi.abs());
    if hi - lo > magnitude * MIN_RELATIVE_SPAN && hi - lo > f64::MIN_POSITIVE * 1e6 {
        return (lo, hi);
    }
    let mid = lo / 2.0 + hi / 2.0;
    let half = if mid.abs() < 1e-290 { 1.0 } else { mid.abs() * 0.05 };
    (mid - half, mid + half)
}

/// `lo..hi` (already widened) with `frac` of the span added on each side.
pub(crate) fn pad(lo: f64, hi: f64, frac: f64) -> (f64, f64) {
    let span = hi - lo;
    (lo - span * frac, hi + span * frac)
}

/// The range of values drawn from zero (bars, counts, latencies): it includes zero, with 6 %
/// headroom on the side(s) where the data are.
pub(crate) fn from_zero(lo: f64, hi: f64) -> (f64, f64) {
    let (lo, hi) = widen(lo.min(0.0), hi.max(0.0));
    let (padded_lo, padded_hi) = pad(lo, hi, 0.06);
    (if lo < 0.0 { padded_lo } else { 0.0 }, if hi > 0.0 { padded_hi } else { 0.0 })
}

/// One axis: its range, the labelled ticks, and unlabelled minor grid positions.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub ticks: Vec<f64>,
    pub labels: Vec<String>,
    pub minor: Vec<f64>,
}

impl Axis {
    /// The label of tick `v` (the ticks are plotters' key points, so they compare equal).
    pub(crate) fn label_of(&self, v: f64) -> String {
        self.ticks.iter().position(|t| *t == v).and_then(|i| self.labels.get(i).cloned()).unwrap_or_default()
    }

    /// A linear axis over `lo..hi` (widened if needed) with about `target` ticks; with
    /// `integer`, ticks are whole numbers (counts).
    pub(crate) fn linear(lo: f64, hi: f64, target: usize, integer: bool) -> Axis {
        let (lo, hi) = widen(lo, hi);
        let mut step = nice_step((hi - lo) / target.clamp(2, MAX_TICKS) as f64);
        if integer {
            step = step.max(1.0);
        }
        let ticks = ticks_between(lo, hi, step);
        let format = TickFormat::new(lo, hi, step);
        let labels = ticks.iter().map(|t| format.format(*t)).collect();
        Axis { lo, hi, ticks, labels, minor: Vec::new() }
    }

    /// A logarithmic axis over the positive values `lo..hi`, in log10 units: ticks at
    /// decades (minor lines at 2…9 ×), or at 1-2-5 steps when the range is under a decade.
    pub(crate) fn log10(lo: f64, hi: f64) -> Axis {
        let (a, b) = (lo.max(f64::MIN_POSITIVE).log10(), hi.max(f64::MIN_POSITIVE).log10());
        let (a, b) = if b - a < 1e-6 { (a - 0.5, b + 0.5) } else { pad(a, b, 0.04) };
        let first = a.ceil() as i32;
        let last = b.floor() as i32;
        let decades = last - first + 1;
        let mut ticks = Vec::new();
        let mut minor = Vec::new();
        if decades >= 3 {
            let every = ((decades + 7) / 8).max(1);
            for k in (first..=last).filter(|k| (k - first) % every == 0) {
                ticks.push(f64::from(k));
            }
            if every == 1 {
                for k in (first - 1)..=last {
                    for m in 2..=9 {
                        let t = f64::from(k) + f64::from(m).log10();
                        if t > a && t < b {
                            minor.push(t);
                        }
                    }
                }
            }
        } else {
            // Under three decades: 1-2-5 labelled, the other multiples as minor lines.
            for k in (first - 1)..=last {
                for m in 1..=9 {
                    let t = f64::from(k) + f64::from(m).log10();
                    if t >= a && t <= b {
                        if [1, 2, 5].contains(&m) {
                            ticks.push(t);
                        } else {
                            minor.push(t);
                        }
                    }
                }
            }
            if ticks.len() < 2 {
                let linear = Axis::linear(10f64.powf(a), 10f64.powf(b), 4, false);
                ticks = linear.ticks.iter().filter(|v| **v > 0.0).map(|v| v.log10()).collect();
                minor.clear();
            }
        }
        let labels = ticks.iter().map(|t| format_value(10f64.powf(*t))).collect();
        Axis { lo: a, hi: b, ticks, labels, minor }
    }
}

/// An [`Axis`] as a plotters coordinate: linear over `lo..hi`, its key points our ticks (bold
/// grid lines, labelled) and minor positions (light grid lines).
#[derive(Debug, Clone)]
pub(crate) struct Scale {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    minor: Vec<f64>,
}

impl Axis {
    /// The coordinate; without `ticks`, no grid lines or labels along it.
    pub(crate) fn scale(&self, ticks: bool) -> Scale {
        Scale {
            lo: self.lo,
            hi: self.hi,
            ticks: if ticks { self.ticks.clone() } else { Vec::new() },
            minor: if ticks { self.minor.clone() } else { Vec::new() },
        }
    }
}

impl Ranged for Scale {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        // As plotters' own f64 coordinate (the span is never zero: see `widen`).
        let t = (*value - self.lo) / (self.hi - self.lo);
        let length = f64::from(limit.1) - f64::from(limit.0);
        (f64::from(limit.0) + (length * t + 1e-3).floor()).clamp(-1e9, 1e9) as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() { self.minor.clone() } else { self.ticks.clone() }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// The smallest of 1, 2, 2.5, 5 × 10^k that is at least `raw`.
pub(crate) fn nice_step(raw: f64) -> f64 {
    if !(raw > 0.0) || !raw.is_finite() {
        return 1.0;
    }
    let magnitude = 10f64.powf(raw.log10().floor());
    let norm = raw / magnitude;
    let nice = [1.0, 2.0, 2.5, 5.0, 10.0].into_iter().find(|n| *n >= norm * (1.0 - 1e-12)).unwrap_or(10.0);
    nice * magnitude
}

/// The multiples of `step` in `lo..=hi`, at most [`MAX_TICKS`] of them (thinned if more).
fn ticks_between(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let k0 = (lo / step - 1e-9).ceil();
    let k1 = (hi / step + 1e-9).floor();
    if !(k1 >= k0) {
        return Vec::new();
    }
    let count = (k1 - k0) as usize + 1;
    let every = count.div_ceil(MAX_TICKS).max(1);
    (0..count)
        .step_by(every)
        .map(|i| {
            let t = (k0 + i as f64) * step;
            if t.abs() < step * 1e-9 { 0.0 } else { t }
        })
        .collect()
}

/// How the ticks of one axis are written: all with the same number of decimals, in scientific
/// notation when the values are large or small.
#[derive(Debug, Clone, Copy)]
struct TickFormat {
    scientific: bool,
    step: f64,
    decimals: usize,
}

impl TickFormat {
    fn new(lo: f64, hi: f64, step: f64) -> Self {
        let magnitude = lo.abs().max(hi.abs());
        let scientific = !(1e-3..1e6).contains(&magnitude);
        Self { scientific, step, decimals: decimals_for(step) }
    }

    fn format(&self, v: f64) -> String {
        if v == 0.0 {
            return "0".to_owned();
        }
        let text = if self.scientific {
            // Significant digits from the value's decade down to the step's last digit.
            let step_decade = self.step.log10().floor();
            let step_digits = decimals_for(self.step / 10f64.powf(step_decade)) as f64;
            let digits = (v.abs().log10().floor() - step_decade + step_digits).clamp(0.0, 6.0);
            format!("{:.*e}", digits as usize, v)
        } else {
            format!("{:.*}", self.decimals, v)
        };
        typographic_minus(&text)
    }
}

/// The decimals needed to write multiples of `step` exactly (at most 12).
fn decimals_for(step: f64) -> usize {
    (0..12)
        .find(|d| {
            let scaled = step * 10f64.powi(*d as i32);
            (scaled - scaled.round()).abs() < 1e-6 * scaled.abs().max(1.0)
        })
        .unwrap_or(12)
}

/// A value written for a tick label or a colour bar: up to 4 significant digits, scientific
/// outside 1e-3..1e6.
pub(crate) fn format_value(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v.is_nan() { "NaN".to_owned() } else { typographic_minus(&format!("{v}")).replace("inf", "∞") };
    }
    let magnitude = v.abs();
    let text = if (1e-3..1e6).contains(&magnitude) {
        let decimals = (3 - magnitude.log10().floor() as i32).clamp(0, 6) as usize;
        let s = format!("{v:.decimals$}");
        if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_owned() } else { s }
    } else {
        let s = format!("{v:.3e}");
        match s.split_once('e') {
            Some((mantissa, exp)) => {
                let mantissa = if mantissa.contains('.') {
                    mantissa.trim_end_matches('0').trim_end_matches('.')
                } else {
                    mantissa
                };
                format!("{mantissa}e{exp}")
            }
            None => s,
        }
    };
    typographic_minus(&text)
}

/// `-` written as the minus sign U+2212, and a negative zero as zero.
fn typographic_minus(text: &str) -> String {
    let text = text.replace('-', "−");
    if text.trim_start_matches('−').chars().all(|c| c == '0' || c == '.') {
        text.trim_start_matches('−').to_owned()
    } else {
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps() {
        assert_eq!(nice_step(0.7), 1.0);
        assert_eq!(nice_step(1.3), 2.0);
        assert_eq!(nice_step(2.2), 2.5);
        assert_eq!(nice_step(3.0), 5.0);
        assert_eq!(nice_step(7.0), 10.0);
        assert!((nice_step(0.0031) - 0.005).abs() < 1e-15);
        assert_eq!(nice_step(0.0), 1.0);
        assert_eq!(nice_step(f64::NAN), 1.0);
    }

    #[test]
    fn linear_ticks_and_labels() {
        let axis = Axis::linear(0.0, 1.0, 5, false);
        assert_eq!(axis.labels, ["0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        let axis = Axis::linear(-2.5, 2.5, 4, false);
        assert_eq!(axis.labels, ["−2", "0", "2"]);
        let axis = Axis::linear(0.0, 3.0, 8, true);
        assert_eq!(axis.labels, ["0", "1", "2", "3"]);
        let axis = Axis::linear(0.0, 4.0e7, 4, false);
        assert_eq!(axis.labels, ["0", "1e7", "2e7", "3e7", "4e7"]);
        let axis = Axis::linear(1.0e7, 1.4e7, 2, false);
        assert_eq!(axis.labels, ["1.0e7", "1.2e7", "1.4e7"]);
    }

    #[test]
    fn degenerate_and_extreme_ranges_stay_finite_and_bounded() {
        for (lo, hi) in [
            (0.0, 0.0),
            (5.0, 5.0),
            (1.0, 1.0 + 1e-15),
            (-LIMIT, LIMIT),
            (LIMIT, LIMIT),
            (1e-310, 2e-310),
            (-1e-300, 1e-300),
        ] {
            for integer in [false, true] {
                let axis = Axis::linear(lo, hi, 6, integer);
                assert!(axis.lo.is_finite() && axis.hi.is_finite() && axis.hi > axis.lo, "{lo} {hi}: {axis:?}");
                assert!(axis.ticks.len() <= MAX_TICKS, "{lo} {hi}");
                assert!(axis.ticks.iter().all(|t| t.is_finite()));
            }
            let log = Axis::log10(lo.abs().max(1e-300), hi.abs().max(1e-300));
            assert!(log.hi > log.lo && log.ticks.len() <= MAX_TICKS);
        }
        assert_eq!(usable(f64::MAX), Some(LIMIT));
        assert_eq!(usable(f64::NAN), None);
        assert_eq!(usable(f64::NEG_INFINITY), None);
        assert_eq!(extent([f64::NAN, 3.0, -1.0, f64::INFINITY]), Some((-1.0, 3.0)));
        assert_eq!(extent([f64::NAN]), None);
    }

    #[test]
    fn log_axis_ticks_decades() {
        let axis = Axis::log10(0.01, 1000.0);
        assert_eq!(axis.labels, ["0.01", "0.1", "1", "10", "100", "1000"]);
        assert!(!axis.minor.is_empty());
        let axis = Axis::log10(1e-9, 1e-3);
        assert_eq!(axis.labels.first().map(String::as_str), Some("1e−9"));
        let narrow = Axis::log10(1.5, 4.0);
        assert_eq!(narrow.labels, ["2", "3", "4"]);
    }

    #[test]
    fn values_are_written_compactly() {
        assert_eq!(format_value(0.5), "0.5");
        assert_eq!(format_value(12.25), "12.25");
        assert_eq!(format_value(-3.0), "−3");
        assert_eq!(format_value(1234.5678), "1235");
        assert_eq!(format_value(2.5e7), "2.5e7");
        assert_eq!(format_value(-1.0e-5), "−1e−5");
        assert_eq!(format_value(0.0), "0");
        assert_eq!(typographic_minus("-0.0"), "0.0");
    }
}
