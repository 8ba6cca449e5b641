//! The sample report through the public API: its files, and what index.html holds.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use truepose_report::{Block, Page, ReportError, Section, render_page};

#[test]
fn sample_page_files_and_content() {
    let page = common::sample_page();
    let files = render_page(&page).expect("page renders");
    let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "index.html",
            "pose-errors.png",
            "pose-errors.svg",
            "residuals.png",
            "residuals.svg",
            "error-vs-poses.png",
            "error-vs-poses.svg",
            "uncertainty-plane.png",
            "uncertainty-plane.svg",
            "cycle-latency.png",
            "cycle-latency.svg",
        ]
    );
    let html = std::str::from_utf8(&files[0].1).expect("UTF-8");
    assert_eq!(html.matches("@font-face").count(), 1, "the font is embedded once");
    assert_eq!(html.matches("<figure class=\"tp-figure\"").count(), 5);
    assert_eq!(html.matches("<svg ").count(), 5);
    assert!(html.contains("Figure 5."));
    assert!(html.contains("&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt; &amp; &quot;quotes&quot;"));
    assert!(!html.contains("<script>alert"));
    assert!(html.contains("<title>Calibration report — UR5e &quot;cell A&quot;</title>"));
    for (name, bytes) in &files[1..] {
        if name.ends_with(".png") {
            assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{name}");
        } else {
            let svg = std::str::from_utf8(bytes).expect("UTF-8");
            roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }
    if let Some(dir) = std::env::var_os("TRUEPOSE_REPORT_SAMPLE_DIR") {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir).expect("dir");
        for (name, bytes) in &files {
            std::fs::write(dir.join(name), bytes).expect("write");
        }
    }
}

#[test]
fn duplicate_figure_ids_are_an_error_naming_the_id() {
    let mut second = common::histogram();
    second.id = common::bars().id;
    let page = Page {
        title: "t".to_owned(),
        subtitle: String::new(),
        sections: vec![
            Section { title: "a".to_owned(), blocks: vec![Block::Figure(common::bars())] },
            Section { title: "b".to_owned(), blocks: vec![Block::Figure(second)] },
        ],
    };
    match render_page(&page) {
        Err(ReportError::DuplicateId { id }) => assert_eq!(id, "pose-errors"),
        other => panic!("expected DuplicateId, got {other:?}"),
    }
}
