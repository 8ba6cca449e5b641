//! A sample report with one figure of every chart kind, on data shaped like truepose's
//! (deterministic: a fixed-seed generator, no randomness from the machine).

#![allow(dead_code)] // each test binary uses part of it

use truepose_report::{Block, Chart, Figure, Page, Section, Series, XySeries};

/// A small deterministic generator (SplitMix64) with Gaussian draws (Box–Muller).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    pub fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

pub fn bars() -> Figure {
    let mut rng = Rng::new(7);
    let n = 12;
    let before: Vec<f64> = (0..n).map(|_| 1.6 + 0.9 * rng.uniform()).collect();
    let after: Vec<f64> = (0..n).map(|_| 0.08 + 0.12 * rng.uniform()).collect();
    Figure {
        id: "pose-errors".to_owned(),
        title: "Position error per validation pose".to_owned(),
        caption: "Distance between the measured and the modelled marker position at each of 12 \
                  validation poses, with the nominal model (before) and the identified one (after)."
            .to_owned(),
        x_label: "validation pose".to_owned(),
        y_label: "position error (mm)".to_owned(),
        chart: Chart::Bars {
            categories: (1..=n).map(|i| format!("P{i}")).collect(),
            series: vec![Series::new("before calibration", before), Series::new("after calibration", after)],
        },
    }
}

pub fn histogram() -> Figure {
    let mut rng = Rng::new(11);
    let before: Vec<f64> = (0..2000).map(|_| 0.9 * rng.gauss() + 0.35).collect();
    let after: Vec<f64> = (0..2000).map(|_| 0.12 * rng.gauss()).collect();
    Figure {
        id: "residuals".to_owned(),
        title: "Residuals along x, all measurements".to_owned(),
        caption: "Histogram of the x residuals of 2000 measurements before and after identification.".to_owned(),
        x_label: "residual x (mm)".to_owned(),
        y_label: "measurements per bin".to_owned(),
        chart: Chart::Histogram { series: vec![Series::new("before", before), Series::new("after", after)], bins: 60 },
    }
}

pub fn lines() -> Figure {
    let poses = [6.0, 8.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 80.0, 120.0];
    let rms: Vec<(f64, f64)> = poses.iter().map(|n| (*n, 0.06 + 4.0 / (n * n / 10.0 + 1.0))).collect();
    let max: Vec<(f64, f64)> = poses.iter().map(|n| (*n, 0.15 + 9.0 / (n * n / 12.0 + 1.0))).collect();
    let mut rng = Rng::new(3);
    let runs: Vec<(f64, f64)> = poses
        .iter()
        .flat_map(|n| {
            let n = *n;
            let v: Vec<(f64, f64)> =
                (0..3).map(|_| (n, (0.06 + 4.0 / (n * n / 10.0 + 1.0)) * (1.0 + 0.25 * rng.gauss()))).collect();
            v
        })
        .collect();
    Figure {
        id: "error-vs-poses".to_owned(),
        title: "Validation error against the number of measured poses".to_owned(),
        caption: "RMS and largest validation error as the identification uses more poses; dots are \
                  single runs (log scale)."
            .to_owned(),
        x_label: "measured poses".to_owned(),
        y_label: "validation error (mm)".to_owned(),
        chart: Chart::Lines {
            series: vec![
                XySeries::line("largest error", max),
                XySeries::line("RMS error", rms),
                XySeries::markers("single runs (RMS)", runs),
            ],
            log_y: true,
        },
    }
}

pub fn heatmap() -> Figure {
    let x: Vec<f64> = (0..41).map(|i| -400.0 + 20.0 * f64::from(i)).collect();
    let y: Vec<f64> = (0..31).map(|i| 200.0 + 20.0 * f64::from(i)).collect();
    let values = y
        .iter()
        .map(|yy| {
            x.iter()
                .map(|xx| {
                    let r = (xx * xx + yy * yy).sqrt();
                    // Out of reach beyond 850 mm and inside 250 mm: no prediction.
                    if !(250.0..=850.0).contains(&r) {
                        f64::NAN
                    } else {
                        0.018 + 0.04 * ((r - 450.0) / 400.0).powi(2) + 0.01 * (xx / 400.0).powi(2)
                    }
                })
                .collect()
        })
        .collect();
    Figure {
        id: "uncertainty-plane".to_owned(),
        title: "Predicted 1σ position uncertainty, plane z = 300 mm".to_owned(),
        caption: "Predicted standard deviation of the tool position after calibration over the \
                  workspace plane z = 300 mm (base frame); grey cells are out of reach."
            .to_owned(),
        x_label: "x (mm)".to_owned(),
        y_label: "y (mm)".to_owned(),
        chart: Chart::Heatmap { x, y, values, unit: "1σ position (mm)".to_owned() },
    }
}

/// HdrHistogram-style percentile points of a latency distribution (µs).
fn latency_percentiles(base_us: f64, tail: f64, seed: u64) -> Vec<(f64, f64)> {
    let mut rng = Rng::new(seed);
    let mut samples: Vec<f64> = (0..200_000)
        .map(|_| {
            let u = rng.uniform();
            base_us * (1.0 + 0.08 * rng.gauss().abs()) + tail * (-u.ln()).powf(2.2)
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    let mut points = Vec::new();
    let mut k = 0.0_f64;
    while k <= 5.3 {
        let p = 100.0 * (1.0 - 10f64.powf(-k));
        let i = ((p / 100.0) * (samples.len() - 1) as f64).round() as usize;
        points.push((p, samples[i]));
        k += 0.05;
    }
    points
}

pub fn percentiles() -> Figure {
    Figure {
        id: "cycle-latency".to_owned(),
        title: "Controller cycle latency by percentile".to_owned(),
        caption: "Latency from the tracker sample to the joint command, 200 000 cycles per run, \
                  as HdrHistogram plots it."
            .to_owned(),
        x_label: "percentile".to_owned(),
        y_label: "latency (µs)".to_owned(),
        chart: Chart::PercentileDistribution {
            series: vec![
                XySeries::line("baseline run", latency_percentiles(41.0, 6.0, 5)),
                XySeries::line("with memory locking", latency_percentiles(38.0, 2.5, 9)),
            ],
        },
    }
}

/// One figure of every chart kind, in the enum's order.
pub fn every_kind() -> Vec<Figure> {
    vec![bars(), histogram(), lines(), heatmap(), percentiles()]
}

pub fn sample_page() -> Page {
    let mut figures = every_kind().into_iter().map(Block::Figure);
    let mut next = || figures.next().unwrap_or(Block::Paragraph(String::new()));
    Page {
        title: "Calibration report — UR5e \"cell A\"".to_owned(),
        subtitle: "Virtual cell, 60 poses measured, 12 validation poses · truepose 0.1.0".to_owned(),
        sections: vec![
            Section {
                title: "Summary".to_owned(),
                blocks: vec![
                    Block::Paragraph(
                        "The identified model brings the mean position error at the validation \
                         poses from 2.05 mm to 0.14 mm (σ of the tracker: 0.05 mm). Markup in data \
                         is shown as text: <script>alert('x')</script> & \"quotes\"."
                            .to_owned(),
                    ),
                    Block::KeyValues(vec![
                        ("robot".to_owned(), "UR5e, standard DH".to_owned()),
                        ("parameters identified".to_owned(), "27 of 30 (3 unobservable)".to_owned()),
                        ("mean error before → after".to_owned(), "2.05 mm → 0.14 mm".to_owned()),
                        ("largest error after".to_owned(), "0.31 mm ≤ 0.5 mm ✓".to_owned()),
                    ]),
                    Block::Warning(
                        "Joint 6 offset and the tool's z are not separately observable from \
                         position-only data; they were identified as one group."
                            .to_owned(),
                    ),
                ],
            },
            Section { title: "Accuracy".to_owned(), blocks: vec![next(), next(), next()] },
            Section {
                title: "Uncertainty and timing".to_owned(),
                blocks: vec![
                    next(),
                    next(),
                    Block::Table {
                        header: vec![
                            "run".to_owned(),
                            "p50 (µs)".to_owned(),
                            "p99 (µs)".to_owned(),
                            "p99.9 (µs)".to_owned(),
                            "max (µs)".to_owned(),
                        ],
                        rows: vec![
                            vec!["baseline".into(), "44.2".into(), "71.9".into(), "118.3".into(), "402.0".into()],
                            vec![
                                "with memory locking".into(),
                                "40.1".into(),
                                "52.6".into(),
                                "63.0".into(),
                                "151.5".into(),
                            ],
                        ],
                    },
                ],
            },
        ],
    }
}
