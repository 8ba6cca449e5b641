//! A report as one self-contained HTML page: the bundled font once as an `@font-face` data URI,
//! the CSS, every figure inline as SVG with its caption (and links to its PNG and SVG files),
//! and a small script that, once the page and its font have loaded, writes what it sees into
//! `<body data-tp-…>` for [`crate::browser::check`].

use std::collections::HashSet;
use std::fmt::Write as _;

use crate::escape::escape;
use crate::font::{FONT_FAMILY, FONT_STACK, face, font_face_css};
use crate::{DEFAULT_HEIGHT, DEFAULT_WIDTH, Figure, ReportError, SvgFigure, check_id, render_png};

/// A report page: a title, a line under it, and sections.
#[derive(Debug, Clone, PartialEq)]
pub struct Page {
    /// Page title (the `<title>` and the heading).
    pub title: String,
    /// One line under the title (what was run, on what, when); empty for none.
    pub subtitle: String,
    /// The sections, in order (listed in a contents box when there are two or more).
    pub sections: Vec<Section>,
}

/// A titled part of a page.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Section heading.
    pub title: String,
    /// Its content, in order.
    pub blocks: Vec<Block>,
}

/// One piece of a section's content. All text is escaped: it is shown as given, never as markup.
#[derive(Debug, Clone, PartialEq)]
pub enum Block {
    /// A paragraph of text.
    Paragraph(String),
    /// Name–value pairs (settings, results), as a two-column list.
    KeyValues(Vec<(String, String)>),
    /// A table; cells that are numbers are right-aligned.
    Table {
        /// Column headings (empty for none).
        header: Vec<String>,
        /// The rows.
        rows: Vec<Vec<String>>,
    },
    /// A figure, inline as SVG, numbered, with its caption.
    Figure(Figure),
    /// A highlighted warning.
    Warning(String),
}

/// Text whose width the page script measures in the bundled font (no kerning pairs in it).
const PROBE_TEXT: &str = "0123456789 mm";
/// Size in px at which the probe is measured.
const PROBE_PX: f32 = 100.0;

/// Every file of a report: `index.html` (self-contained: the font once as @font-face data URI, the CSS, each figure inline as SVG — or as a data-URI PNG — with its caption) and, per figure, `<id>.png` and `<id>.svg`. Returned as (file name, bytes); the caller writes them.
///
/// The files come in that order: `index.html`, then each figure's PNG and SVG in page order.
/// Figures are [`DEFAULT_WIDTH`] × [`DEFAULT_HEIGHT`].
///
/// # Errors
/// [`ReportError::DuplicateId`] naming an id two figures share, and whatever
/// [`render_png`] reports for a figure.
pub fn render_page(page: &Page) -> Result<Vec<(String, Vec<u8>)>, ReportError> {
    let figures: Vec<&Figure> = page
        .sections
        .iter()
        .flat_map(|s| &s.blocks)
        .filter_map(|b| match b {
            Block::Figure(f) => Some(f),
            _ => None,
        })
        .collect();
    let mut seen = HashSet::new();
    for fig in &figures {
        check_id(&fig.id)?;
        if !seen.insert(fig.id.as_str()) {
            return Err(ReportError::DuplicateId { id: fig.id.clone() });
        }
    }
    let mut files = vec![(String::from("index.html"), Vec::new())];
    // Each figure is drawn once as SVG: written standalone, and inlined in the page.
    let mut inline = Vec::with_capacity(figures.len());
    for fig in &figures {
        let png = render_png(fig, DEFAULT_WIDTH, DEFAULT_HEIGHT)?;
        let svg = SvgFigure::render(fig, DEFAULT_WIDTH, DEFAULT_HEIGHT)?;
        files.push((format!("{}.png", fig.id), png));
        files.push((format!("{}.svg", fig.id), svg.standalone().into_bytes()));
        inline.push(svg.inline());
    }
    files[0].1 = html(page, &inline)?.into_bytes();
    Ok(files)
}

/// The page's HTML; `inline` holds the page's figures as inline SVG, in page order.
fn html(page: &Page, inline: &[String]) -> Result<String, ReportError> {
    let mut out = String::with_capacity(256 * 1024);
    let title = escape(&page.title);
    // `write!` to a String cannot fail; the results are ignored on purpose.
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <meta name=\"generator\" content=\"truepose-report {}\">\n<title>{title}</title>\n\
         <style>\n{}\n{}</style>\n<script>\n{}</script>\n</head>\n<body>\n<main>\n<header>\n\
         <h1>{title}</h1>\n",
        env!("CARGO_PKG_VERSION"),
        font_face_css(),
        CSS.replace("FONT_STACK", FONT_STACK),
        HEAD_SCRIPT.replace("FONT_FAMILY", FONT_FAMILY)
    );
    if !page.subtitle.trim().is_empty() {
        let _ = writeln!(out, "<p class=\"tp-subtitle\">{}</p>", escape(&page.subtitle));
    }
    out.push_str("</header>\n");
    if page.sections.len() >= 2 {
        out.push_str("<nav class=\"tp-toc\" aria-label=\"Contents\">\n<ol>\n");
        for (i, s) in page.sections.iter().enumerate() {
            let _ = writeln!(out, "<li><a href=\"#section-{}\">{}</a></li>", i + 1, escape(&s.title));
        }
        out.push_str("</ol>\n</nav>\n");
    }
    let mut figure_number = 0;
    for (i, section) in page.sections.iter().enumerate() {
        let _ = writeln!(out, "<section id=\"section-{}\">\n<h2>{}</h2>", i + 1, escape(&section.title));
        for block in &section.blocks {
            block_html(&mut out, block, inline, &mut figure_number);
        }
        out.push_str("</section>\n");
    }
    let probe = face()?.width(PROBE_PX, PROBE_TEXT);
    let _ = write!(
        out,
        "</main>\n<footer>Made by truepose-report {} · every figure is also a PNG and an SVG file \
         beside this page.</footer>\n<script>\n{}</script>\n</body>\n</html>\n",
        env!("CARGO_PKG_VERSION"),
        SCRIPT
            .replace("FONT_FAMILY", FONT_FAMILY)
            .replace("PROBE_TEXT", PROBE_TEXT)
            .replace("PROBE_PX", &format!("{PROBE_PX}"))
            .replace("PROBE_WIDTH", &format!("{probe:.3}"))
    );
    Ok(out)
}

fn block_html(out: &mut String, block: &Block, inline: &[String], figure_number: &mut usize) {
    match block {
        Block::Paragraph(text) => {
            let _ = writeln!(out, "<p>{}</p>", escape(text));
        }
        Block::Warning(text) => {
            let _ = writeln!(
                out,
                "<div class=\"tp-warning\" role=\"note\"><span class=\"tp-warning-label\">Warning</span>{}</div>",
                escape(text)
            );
        }
        Block::KeyValues(pairs) => {
            out.push_str("<dl class=\"tp-kv\">\n");
            for (k, v) in pairs {
                let _ = writeln!(out, "<dt>{}</dt><dd>{}</dd>", escape(k), escape(v));
            }
            out.push_str("</dl>\n");
        }
        Block::Table { header, rows } => table_html(out, header, rows),
        Block::Figure(fig) => {
            let svg = inline.get(*figure_number).map_or("", String::as_str);
            *figure_number += 1;
            let id = escape(&fig.id);
            let _ = write!(
                out,
                "<figure class=\"tp-figure\" id=\"fig-{id}\">\n{svg}<figcaption>\
                 <span class=\"tp-fignum\">Figure {}.</span> {} <span class=\"tp-files\">\
                 <a href=\"{id}.png\">PNG</a> · <a href=\"{id}.svg\">SVG</a></span>\
                 </figcaption>\n</figure>\n",
                figure_number,
                escape(&fig.caption)
            );
        }
    }
}

/// Whether a cell reads as a number (right-aligned): `-1.5`, `−0.25`, `12 %`, `3.2e-5`.
fn is_numeric(cell: &str) -> bool {
    let t = cell.trim().trim_end_matches('%').trim_end().replace('−', "-");
    !t.is_empty() && t.parse::<f64>().is_ok()
}

fn table_html(out: &mut String, header: &[String], rows: &[Vec<String>]) {
    let columns = rows.iter().map(Vec::len).chain(std::iter::once(header.len())).max().unwrap_or(0);
    // A column is numeric when every non-empty cell in it is.
    let numeric: Vec<bool> = (0..columns)
        .map(|c| {
            let mut cells = rows.iter().filter_map(|r| r.get(c)).filter(|s| !s.trim().is_empty()).peekable();
            cells.peek().is_some() && cells.all(|s| is_numeric(s))
        })
        .collect();
    let class = |c: usize| if numeric.get(c).copied().unwrap_or(false) { " class=\"num\"" } else { "" };
    out.push_str("<div class=\"tp-table\"><table>\n");
    if !header.is_empty() {
        out.push_str("<thead><tr>");
        for (c, h) in header.iter().enumerate() {
            let _ = write!(out, "<th scope=\"col\"{}>{}</th>", class(c), escape(h));
        }
        out.push_str("</tr></thead>\n");
    }
    out.push_str("<tbody>\n");
    for row in rows {
        out.push_str("<tr>");
        for (c, cell) in row.iter().enumerate() {
            let _ = write!(out, "<td{}>{}</td>", class(c), escape(cell));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody>\n</table></div>\n");
}

const CSS: &str = r#".tp-fonts-pending body{display:none}
:root{--ink:#1f2328;--muted:#57606a;--rule:#d8dee4;--soft:#f6f8fa;--accent:#2f6db5;--warn:#9a6700;--warn-bg:#fff8e5;--warn-edge:#d4a72c}
*{box-sizing:border-box}
html{font-family:FONT_STACK;font-size:15px;line-height:1.55;color:var(--ink);background:#fff;-webkit-text-size-adjust:100%}
body{margin:0}
main{max-width:960px;margin:0 auto;padding:36px 24px 24px}
h1,h2,h3{font-weight:400;line-height:1.25;margin:0}
h1{font-size:1.95rem;letter-spacing:-.01em}
h2{font-size:1.35rem;margin:2.4rem 0 .9rem;padding-bottom:.35rem;border-bottom:1px solid var(--rule)}
p{margin:.7rem 0;max-width:46em}
a{color:var(--accent);text-decoration:none}
a:hover{text-decoration:underline}
.tp-subtitle{color:var(--muted);margin:.35rem 0 0}
header{margin-bottom:1.6rem}
.tp-toc{background:var(--soft);border:1px solid var(--rule);border-radius:6px;padding:.6rem 1.2rem;display:inline-block}
.tp-toc ol{margin:0;padding-left:1.3rem}
.tp-toc li{margin:.1rem 0}
.tp-kv{display:grid;grid-template-columns:max-content 1fr;gap:.3rem 1.6rem;margin:1rem 0}
.tp-kv dt{color:var(--muted)}
.tp-kv dd{margin:0;font-variant-numeric:tabular-nums}
.tp-table{overflow-x:auto;margin:1rem 0}
table{border-collapse:collapse;font-variant-numeric:tabular-nums}
th,td{padding:.38rem .8rem;text-align:left;border-bottom:1px solid var(--rule);vertical-align:top}
th{font-weight:400;color:var(--muted);border-bottom:2px solid #afb8c1}
tbody tr:nth-child(even){background:#fbfcfd}
.num{text-align:right}
.tp-warning{background:var(--warn-bg);border-left:4px solid var(--warn-edge);border-radius:0 6px 6px 0;padding:.65rem 1rem;margin:1rem 0}
.tp-warning-label{color:var(--warn);text-transform:uppercase;letter-spacing:.06em;font-size:.8rem;margin-right:.7rem}
figure.tp-figure{margin:1.6rem 0}
figure.tp-figure svg{display:block;width:100%;max-width:900px;height:auto;border:1px solid #eef0f2;border-radius:4px}
figure.tp-figure svg text{font-family:FONT_STACK}
figure.tp-figure svg rect{shape-rendering:crispEdges}
figcaption{color:var(--muted);font-size:.93rem;margin-top:.5rem;max-width:900px}
.tp-fignum{color:var(--ink)}
.tp-files{white-space:nowrap;margin-left:.4rem;font-size:.85rem}
footer{max-width:960px;margin:0 auto;padding:1.2rem 24px 2.4rem;color:var(--muted);font-size:.85rem;border-top:1px solid var(--rule)}
@media print{main{padding:0}.tp-files{display:none}figure.tp-figure{break-inside:avoid}}
"#;

/// Holds the page's layout back until its own font is ready (milliseconds: it is inline; at
/// most 3 s), so that text is never laid out in a fallback font first. Without this, Chromium
/// with no fonts at all intermittently fails the inline font's load (seen with Chromium 156:
/// about one load in four). Without JavaScript the class is never set and nothing waits.
const HEAD_SCRIPT: &str = r#"(function () {
  'use strict';
  var root = document.documentElement;
  var show = function () { root.classList.remove('tp-fonts-pending'); };
  if (!document.fonts || !document.fonts.load) { return; }
  root.classList.add('tp-fonts-pending');
  setTimeout(show, 3000);
  document.fonts.load("12px 'FONT_FAMILY'").then(show, show);
})();
"#;

/// Reports the page to a headless browser: figures, figures drawn, whether the bundled font is
/// the one text is drawn in (loaded, and a probe text measures as the font's own metrics say).
const SCRIPT: &str = r#"(function () {
  'use strict';
  function probeWidth() {
    var c = document.createElement('canvas').getContext('2d');
    c.font = "PROBE_PXpx 'FONT_FAMILY'";
    return c.measureText('PROBE_TEXT').width;
  }
  function report() {
    document.documentElement.classList.remove('tp-fonts-pending');
    var figures = document.querySelectorAll('figure.tp-figure');
    var drawn = 0;
    for (var i = 0; i < figures.length; i++) {
      var g = figures[i].querySelector('svg, img');
      if (!g) { continue; }
      var r = g.getBoundingClientRect();
      var ok = r.width > 0 && r.height > 0;
      if (g.tagName.toLowerCase() === 'img') {
        ok = ok && g.complete && g.naturalWidth > 0;
      } else {
        ok = ok && g.querySelector('rect, path, polyline, polygon, circle, line, text') !== null;
      }
      if (ok) { drawn++; }
    }
    var loaded = false;
    document.fonts.forEach(function (f) {
      if (f.family.replace(/["']/g, '') === 'FONT_FAMILY' && f.status === 'loaded') { loaded = true; }
    });
    var width = probeWidth();
    var metricsMatch = Math.abs(width - PROBE_WIDTH) <= 0.02 * PROBE_WIDTH;
    var d = document.body.dataset;
    d.tpFigures = String(figures.length);
    d.tpRendered = String(drawn);
    d.tpFont = String(loaded && metricsMatch && document.fonts.check("12px 'FONT_FAMILY'"));
    d.tpProbeWidth = width.toFixed(2);
    d.tpHeight = String(Math.ceil(document.documentElement.scrollHeight));
  }
  window.addEventListener('load', function () {
    document.fonts.load("12px 'FONT_FAMILY'")
      .then(function () { return document.fonts.ready; })
      .then(report, report);
  });
})();
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_user_string_is_escaped_and_files_come_in_order() {
        let h = |tag: &str| format!("<{tag} x='1'>&\"</{tag}>");
        let fig = |id: &str| Figure {
            id: id.to_owned(),
            title: h("t"),
            caption: h("c"),
            x_label: h("x"),
            y_label: h("y"),
            chart: crate::Chart::Lines {
                series: vec![crate::XySeries::line(h("s"), vec![(0.0, 1.0), (1.0, 2.0)])],
                log_y: false,
            },
        };
        let page = Page {
            title: h("title"),
            subtitle: h("sub"),
            sections: vec![
                Section {
                    title: h("section"),
                    blocks: vec![
                        Block::Paragraph(h("p")),
                        Block::KeyValues(vec![(h("k"), h("v"))]),
                        Block::Table { header: vec![h("th")], rows: vec![vec![h("td")]] },
                        Block::Warning(h("w")),
                        Block::Figure(fig("one")),
                    ],
                },
                Section { title: "second".to_owned(), blocks: vec![Block::Figure(fig("two"))] },
            ],
        };
        let files = render_page(&page).expect("page");
        let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["index.html", "one.png", "one.svg", "two.png", "two.svg"]);
        let html = String::from_utf8(files[0].1.clone()).expect("UTF-8");
        for tag in ["title", "sub", "section", "p", "k", "v", "th", "td", "w", "c", "t", "x", "y", "s"] {
            assert!(!html.contains(&format!("<{tag} x=")), "<{tag}> passed through");
        }
        assert!(html.contains("&lt;p x=&#39;1&#39;&gt;&amp;&quot;&lt;/p&gt;"));
        assert_eq!(html.matches("@font-face").count(), 1);
        assert_eq!(html.matches("<figure class=\"tp-figure\"").count(), 2);
        assert!(html.contains("<a href=\"#section-2\">second</a>"), "contents list");
        assert!(html.contains("Figure 2."));
    }

    #[test]
    fn numeric_cells() {
        for s in ["1", "-1.5", "−0.25", "12 %", "3.2e-5", " 7 "] {
            assert!(is_numeric(s), "{s}");
        }
        for s in ["", "mm", "1.5 mm", "n/a", "%"] {
            assert!(!is_numeric(s), "{s}");
        }
    }

    #[test]
    fn table_right_aligns_numeric_columns_only() {
        let mut out = String::new();
        let rows = vec![vec!["pose 1".to_owned(), "0.25".to_owned()], vec!["pose <2>".to_owned(), "−1".to_owned()]];
        table_html(&mut out, &["pose".to_owned(), "error (mm)".to_owned()], &rows);
        assert!(out.contains("<th scope=\"col\">pose</th><th scope=\"col\" class=\"num\">error (mm)</th>"), "{out}");
        assert!(out.contains("<td>pose &lt;2&gt;</td><td class=\"num\">−1</td>"), "{out}");
    }
}
