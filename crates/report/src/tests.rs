//! Unit tests of the figure API: ids, sizes, shapes, every chart kind to PNG and SVG, bad data.

use super::*;
use crate::plot::PALETTE;

fn figure(id: &str, chart: Chart) -> Figure {
    Figure {
        id: id.to_owned(),
        title: format!("{id} title"),
        caption: String::new(),
        x_label: "x (mm)".to_owned(),
        y_label: "y (mm)".to_owned(),
        chart,
    }
}

fn bars(values: [Vec<f64>; 2]) -> Chart {
    let [before, after] = values;
    Chart::Bars {
        categories: (1..=before.len()).map(|i| format!("P{i}")).collect(),
        series: vec![Series::new("before", before), Series::new("after", after)],
    }
}

/// One chart of every kind with ordinary data.
fn every_kind() -> Vec<Figure> {
    let ramp: Vec<f64> = (0..200).map(|i| (f64::from(i) * 0.37).sin() * 2.0).collect();
    vec![
        figure("bars", bars([vec![2.0, 1.5, 2.5], vec![0.2, 0.1, 0.3]])),
        figure(
            "histogram",
            Chart::Histogram {
                series: vec![
                    Series::new("before", ramp.clone()),
                    Series::new("after", ramp.iter().map(|v| v / 5.0).collect()),
                ],
                bins: 30,
            },
        ),
        figure(
            "lines",
            Chart::Lines {
                series: vec![
                    XySeries::line("rms", (1..20).map(|i| (f64::from(i), 1.0 / f64::from(i))).collect()),
                    XySeries::markers("runs", (1..20).map(|i| (f64::from(i), 1.2 / f64::from(i))).collect()),
                ],
                log_y: true,
            },
        ),
        figure(
            "heatmap",
            Chart::Heatmap {
                x: vec![0.0, 10.0, 20.0, 30.0],
                y: vec![0.0, 10.0, 20.0],
                values: vec![vec![0.1, 0.2, 0.3, 0.4], vec![0.2, f64::NAN, 0.4, 0.5], vec![0.3, 0.4, 0.5, 0.6]],
                unit: "mm".to_owned(),
            },
        ),
        figure(
            "percentiles",
            Chart::PercentileDistribution {
                series: vec![
                    XySeries::line("run a", vec![(0.0, 10.0), (90.0, 12.0), (99.0, 15.0), (99.9, 30.0), (99.99, 80.0)]),
                    XySeries::line("run b", vec![(0.0, 9.0), (90.0, 10.0), (99.0, 11.0), (99.9, 14.0), (99.99, 20.0)]),
                ],
            },
        ),
    ]
}

/// The same kinds with nothing drawable in them.
fn every_kind_without_data() -> Vec<Figure> {
    let nan = f64::NAN;
    vec![
        figure("bars", bars([vec![nan, nan], vec![nan, f64::INFINITY]])),
        figure("bars-empty", Chart::Bars { categories: Vec::new(), series: Vec::new() }),
        figure(
            "histogram",
            Chart::Histogram { series: vec![Series::new("a", vec![nan; 5]), Series::new("b", Vec::new())], bins: 10 },
        ),
        figure("lines", Chart::Lines { series: vec![XySeries::line("a", vec![(nan, 1.0), (1.0, nan)])], log_y: false }),
        figure(
            "lines-log",
            Chart::Lines { series: vec![XySeries::line("a", vec![(1.0, 0.0), (2.0, -1.0)])], log_y: true },
        ),
        figure(
            "heatmap",
            Chart::Heatmap { x: vec![0.0, 1.0], y: vec![0.0], values: vec![vec![nan, nan]], unit: "mm".to_owned() },
        ),
        figure(
            "heatmap-empty",
            Chart::Heatmap { x: Vec::new(), y: Vec::new(), values: Vec::new(), unit: String::new() },
        ),
        figure(
            "percentiles",
            Chart::PercentileDistribution {
                series: vec![XySeries::line("a", vec![(100.0, 1.0), (-5.0, 2.0), (50.0, nan)])],
            },
        ),
        figure("percentiles-empty", Chart::PercentileDistribution { series: Vec::new() }),
    ]
}

/// Decodes a PNG; returns (width, height, RGB pixels).
fn decode(png_bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    assert!(png_bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "PNG signature");
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Pixels within `tol` of `color` in each channel.
fn count_color(rgb: &[u8], color: plotters::style::RGBColor, tol: u8) -> usize {
    rgb.chunks_exact(3)
        .filter(|p| p[0].abs_diff(color.0) <= tol && p[1].abs_diff(color.1) <= tol && p[2].abs_diff(color.2) <= tol)
        .count()
}

/// Checks an SVG parses as XML, embeds the font, and names no font family but ours and the
/// generic fallback.
fn check_svg(svg: &str) {
    let doc = roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("not well-formed: {e}"));
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    assert!(svg.contains("@font-face{font-family:'Truepose Sans';src:url(data:font/ttf;base64,"));
    let mut families = 0;
    for (at, _) in svg.match_indices("font-family") {
        let rest = &svg[at + "font-family".len()..];
        let value = if let Some(v) = rest.strip_prefix("=\"") {
            &v[..v.find('"').expect("attribute end")]
        } else if let Some(v) = rest.strip_prefix(':') {
            &v[..v.find([';', '}']).expect("declaration end")]
        } else {
            panic!("font-family neither attribute nor declaration: {}", &rest[..rest.len().min(40)]);
        };
        for family in value.split(',') {
            let family = family.trim().trim_matches(|c| c == '\'' || c == '"');
            assert!(family == FONT_FAMILY || family == "sans-serif", "foreign font family {family:?}");
            families += 1;
        }
    }
    assert!(families >= 3, "the @font-face, the text rule and the <text>s name the family");
}

#[test]
fn figure_ids_are_file_stems() {
    for id in ["a", "pose-errors", "fig_1", "0", &"x".repeat(64)] {
        assert!(check_id(id).is_ok(), "{id:?}");
    }
    for id in ["", "A", "a b", "a/b", "a.png", "../x", "é", "a\u{0}", &"x".repeat(65)] {
        match check_id(id) {
            Err(ReportError::InvalidId { id: got }) => assert_eq!(got, id),
            other => panic!("{id:?}: {other:?}"),
        }
    }
    let mut fig = every_kind().remove(0);
    fig.id = "Bad Id".to_owned();
    assert!(matches!(render_png(&fig, 900, 500), Err(ReportError::InvalidId { .. })));
    assert!(matches!(render_svg(&fig, 900, 500), Err(ReportError::InvalidId { .. })));
}

#[test]
fn every_chart_kind_renders_to_png_and_svg() {
    for fig in every_kind() {
        let png_bytes = render_png(&fig, DEFAULT_WIDTH, DEFAULT_HEIGHT).unwrap_or_else(|e| panic!("{}: {e}", fig.id));
        let (w, h, rgb) = decode(&png_bytes);
        assert_eq!((w, h), (DEFAULT_WIDTH, DEFAULT_HEIGHT), "{}", fig.id);
        // The first series' colour is drawn (a bar, a fill edge, a line; viridis for the map).
        if !matches!(fig.chart, Chart::Heatmap { .. }) {
            assert!(count_color(&rgb, PALETTE[0], 6) > 50, "{}: first series not drawn", fig.id);
        }
        // The title is rasterised: dark pixels in the top-left band.
        let dark_in_title = (10..36)
            .flat_map(|y| (10..200).map(move |x| (y * w as usize + x) * 3))
            .filter(|i| rgb[*i] < 100 && rgb[i + 1] < 100 && rgb[i + 2] < 100)
            .count();
        assert!(dark_in_title > 30, "{}: no title text", fig.id);

        let svg = render_svg(&fig, DEFAULT_WIDTH, DEFAULT_HEIGHT).unwrap_or_else(|e| panic!("{}: {e}", fig.id));
        check_svg(&svg);
        assert!(svg.contains(&format!(">\n{} title\n</text>", fig.id)), "{}: title text", fig.id);
        assert!(!svg.contains("No data"), "{}", fig.id);
    }
}

#[test]
fn charts_without_usable_data_become_no_data_figures() {
    for fig in every_kind_without_data() {
        let svg = render_svg(&fig, DEFAULT_WIDTH, DEFAULT_HEIGHT).unwrap_or_else(|e| panic!("{}: {e}", fig.id));
        check_svg(&svg);
        assert!(svg.contains("No data"), "{}", fig.id);
        let (_, _, rgb) = decode(&render_png(&fig, DEFAULT_WIDTH, DEFAULT_HEIGHT).expect("png"));
        for color in PALETTE {
            assert_eq!(count_color(&rgb, color, 2), 0, "{}: a series was drawn", fig.id);
        }
    }
}

#[test]
fn heatmap_cells_without_data_are_grey() {
    let fig = every_kind().remove(3);
    let (_, _, rgb) = decode(&render_png(&fig, 900, 500).expect("png"));
    // One of twelve cells is NaN: a big grey patch, plus the legend swatch.
    assert!(count_color(&rgb, plot::NO_DATA, 2) > 2000);
    let mut full = fig.clone();
    if let Chart::Heatmap { values, .. } = &mut full.chart {
        values[1][1] = 0.3;
    }
    let (_, _, rgb) = decode(&render_png(&full, 900, 500).expect("png"));
    assert_eq!(count_color(&rgb, plot::NO_DATA, 2), 0);
}

#[test]
fn huge_tiny_and_odd_values_render() {
    let huge = [f64::MAX, -f64::MAX, 1e300, -1e300, f64::MIN_POSITIVE, 5e-324, 0.0, f64::NAN];
    let pts: Vec<(f64, f64)> = huge.iter().zip(huge.iter().rev()).map(|(a, b)| (*a, *b)).collect();
    let figures = vec![
        figure("bars", bars([huge[..4].to_vec(), huge[4..].to_vec()])),
        figure("bars-one", bars([vec![1e300], vec![1e300]])),
        figure("histogram", Chart::Histogram { series: vec![Series::new("a", huge.to_vec())], bins: 10_000 }),
        figure("histogram-one", Chart::Histogram { series: vec![Series::new("a", vec![3.0; 10])], bins: 1 }),
        figure("lines", Chart::Lines { series: vec![XySeries::line("a", pts.clone())], log_y: false }),
        figure("lines-log", Chart::Lines { series: vec![XySeries::markers("a", pts.clone())], log_y: true }),
        figure("lines-point", Chart::Lines { series: vec![XySeries::line("a", vec![(1.0, 1.0)])], log_y: false }),
        figure(
            "heatmap",
            Chart::Heatmap {
                x: vec![-1e300, 1e300],
                y: vec![f64::MIN_POSITIVE],
                values: vec![vec![f64::MAX, 1.0]],
                unit: "mm".to_owned(),
            },
        ),
        figure(
            "heatmap-one",
            Chart::Heatmap { x: vec![5.0], y: vec![5.0], values: vec![vec![2.0]], unit: String::new() },
        ),
        figure(
            "percentiles",
            Chart::PercentileDistribution {
                series: vec![XySeries::line("a", vec![(0.0, 1e300), (99.999_999_999_999, -1e300), (1e-300, 0.0)])],
            },
        ),
    ];
    for fig in figures {
        let svg = render_svg(&fig, 900, 500).unwrap_or_else(|e| panic!("{}: {e}", fig.id));
        check_svg(&svg);
        decode(&render_png(&fig, 900, 500).unwrap_or_else(|e| panic!("{}: {e}", fig.id)));
    }
}

#[test]
fn data_of_the_wrong_shape_is_an_error_naming_it() {
    let cases = [
        (bars([vec![1.0, 2.0], vec![1.0]]), "bar series \"after\" has 1 values for 2 categories"),
        (Chart::Histogram { series: Vec::new(), bins: 0 }, "bins is 0"),
        (Chart::Histogram { series: Vec::new(), bins: 10_001 }, "bins is 10001"),
        (
            Chart::Heatmap { x: vec![0.0, 1.0], y: vec![0.0], values: vec![vec![1.0]], unit: String::new() },
            "row 0 has 1 values for 2 x values",
        ),
    ];
    for (chart, reason) in cases {
        let fig = figure("shape", chart);
        for result in [render_png(&fig, 900, 500).map(|_| ()), render_svg(&fig, 900, 500).map(|_| ())] {
            match result {
                Err(ReportError::InvalidChart { id, reason: got }) => {
                    assert_eq!(id, "shape");
                    assert!(got.contains(reason), "{got:?} lacks {reason:?}");
                }
                other => panic!("{reason}: {other:?}"),
            }
        }
    }
}

#[test]
fn sizes_outside_the_limits_are_refused_and_the_smallest_lays_out() {
    let fig = every_kind().remove(0);
    for (w, h) in [(0, 0), (MIN_SIZE.0 - 1, 500), (900, MIN_SIZE.1 - 1), (MAX_SIDE + 1, 500)] {
        match render_png(&fig, w, h) {
            Err(ReportError::InvalidSize { width, height, .. }) => assert_eq!((width, height), (w, h)),
            other => panic!("{w}×{h}: {other:?}"),
        }
        assert!(matches!(render_svg(&fig, w, h), Err(ReportError::InvalidSize { .. })));
    }
    for fig in every_kind().into_iter().chain(every_kind_without_data()) {
        let (w, h, _) = decode(&render_png(&fig, MIN_SIZE.0, MIN_SIZE.1).unwrap_or_else(|e| panic!("{}: {e}", fig.id)));
        assert_eq!((w, h), MIN_SIZE);
        check_svg(&render_svg(&fig, MIN_SIZE.0, MIN_SIZE.1).expect("svg"));
    }
}

#[test]
fn user_text_is_escaped_in_svg() {
    let hostile = r#"<b onload="x">&'</b>"#;
    let escaped = "&lt;b onload=&quot;x&quot;&gt;&amp;&#39;&lt;/b&gt;";
    let mut fig = every_kind().remove(0);
    fig.title = hostile.to_owned();
    fig.x_label = hostile.to_owned();
    if let Chart::Bars { categories, series } = &mut fig.chart {
        categories[0] = hostile.to_owned();
        series[0].name = hostile.to_owned();
    }
    let svg = render_svg(&fig, 900, 500).expect("svg");
    check_svg(&svg);
    assert!(!svg.contains("<b"), "markup passed through");
    assert!(svg.contains(&format!("<title>{escaped}</title>")));
    // plotters escapes the text it writes (apostrophe as &apos;).
    assert!(svg.matches("&lt;b onload=&quot;x&quot;&gt;&amp;&apos;&lt;/b&gt;").count() >= 3, "{svg}");

    let mut map = every_kind().remove(3);
    if let Chart::Heatmap { unit, .. } = &mut map.chart {
        *unit = hostile.to_owned();
    }
    let svg = render_svg(&map, 900, 500).expect("svg");
    check_svg(&svg);
    assert!(!svg.contains("<b"));
}

#[test]
fn inline_svg_leaves_the_font_to_the_page() {
    let fig = every_kind().remove(1);
    let svg = SvgFigure::render(&fig, 900, 500).expect("svg");
    let inline = svg.inline();
    assert_eq!(svg.standalone(), render_svg(&fig, 900, 500).expect("standalone"));
    assert!(inline.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"900\" height=\"500\""));
    assert!(!inline.contains("@font-face") && !inline.contains("<style"));
    assert!(inline.contains("aria-label=\"histogram title\""));
    roxmltree::Document::parse(&inline).expect("well-formed");
}

#[test]
fn png_and_svg_put_the_text_in_the_same_place() {
    // The SVG's title is anchored at (16, 13) with dy = 0.76em; the PNG's title glyphs must
    // sit there: their top within a couple of pixels of the cap height below the anchor.
    let mut fig = every_kind().remove(0);
    fig.title = "HEIGHT".to_owned();
    let svg = render_svg(&fig, 900, 500).expect("svg");
    assert!(svg.contains("<text x=\"16\" y=\"13\" dy=\"0.76em\""), "title anchor moved");
    let (w, _, rgb) = decode(&render_png(&fig, 900, 500).expect("png"));
    let dark_rows: Vec<usize> = (0..38).filter(|y| (16..120).any(|x| rgb[(y * w as usize + x) * 3] < 120)).collect();
    let (top, bottom) = (dark_rows[0], dark_rows[dark_rows.len() - 1]);
    // 17 px em: baseline at 13 + 0.76 em = 25.9, capitals (0.73 em) from 13.5.
    assert!((12..=15).contains(&top), "title top at {top}");
    assert!((24..=26).contains(&bottom), "title bottom at {bottom}");
    let left = (0..200).find(|x| dark_rows.iter().any(|y| rgb[(y * w as usize + x) * 3] < 120));
    assert!(matches!(left, Some(16..=18)), "title starts at {left:?}");
}
