//! Shared helpers of the benchmark binaries: HDR histogram reporting and machine facts.

use hdrhistogram::Histogram;

/// A histogram for values in `unit`s, 1 to 10^12, 3 significant digits.
pub fn histogram() -> Histogram<u64> {
    match Histogram::new_with_bounds(1, 1_000_000_000_000, 3) {
        Ok(h) => h,
        Err(e) => panic!("histogram bounds: {e}"),
    }
}

/// `p50 / p99 / p99.9 / max` of a histogram recorded in `scale` units per `unit`.
pub fn percentiles(h: &Histogram<u64>, scale: f64, unit: &str) -> String {
    let q = |x: f64| h.value_at_quantile(x) as f64 / scale;
    format!(
        "p50 {:>9.3} {unit}  p99 {:>9.3} {unit}  p99.9 {:>9.3} {unit}  max {:>9.3} {unit}  (n = {})",
        q(0.5),
        q(0.99),
        q(0.999),
        h.max() as f64 / scale,
        h.len()
    )
}

/// `p50 / p99 / p99.9 / max` of a controller report's percentiles (µs), `digits` after the point.
pub fn report_percentiles(x: &truepose_controller::Percentiles, digits: usize) -> String {
    format!(
        "p50 {:>8.d$} µs  p99 {:>8.d$} µs  p99.9 {:>8.d$} µs  max {:>8.d$} µs  (n = {})",
        x.p50_us,
        x.p99_us,
        x.p999_us,
        x.max_us,
        x.count,
        d = digits
    )
}

/// One line about the machine: CPU model and core count, from /proc/cpuinfo.
pub fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .unwrap_or("unknown CPU")
        .trim()
        .to_owned();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!("{model}, {cores} CPUs")
}
