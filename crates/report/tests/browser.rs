//! The sample report (one figure of every chart kind) in a real headless browser with no
//! system fonts: every figure is drawn and the bundled font is the one in use.
//!
//! `TRUEPOSE_REPORT_SAMPLE_DIR=/some/dir` keeps the page, its files and the screenshot there;
//! otherwise they go to a temporary directory that is removed when the test passes.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::path::PathBuf;

use truepose_report::{browser, render_page};

#[test]
#[ignore = "needs chromium (apt-get install chromium)"]
fn sample_page_renders_with_its_own_font_and_every_figure() {
    let (dir, keep) = match std::env::var_os("TRUEPOSE_REPORT_SAMPLE_DIR") {
        Some(d) => (PathBuf::from(d), true),
        None => (std::env::temp_dir().join(format!("truepose-report-browser-{}", std::process::id())), false),
    };
    std::fs::create_dir_all(&dir).expect("sample directory");
    let page = common::sample_page();
    for (name, bytes) in render_page(&page).expect("page renders") {
        std::fs::write(dir.join(&name), bytes).expect("write file");
    }
    let index = dir.join("index.html");

    let check = browser::check(&index).expect("browser check");
    println!("browser check: {check:?}");
    assert_eq!(check.figures, 5, "{check:?}");
    assert_eq!(check.figures_rendered, 5, "{check:?}");
    assert!(check.font_loaded, "the bundled font is not the one in use: {check:?}");
    assert_eq!(check.title, page.title);

    let shot = dir.join("screenshot.png");
    browser::screenshot(&index, &shot).expect("screenshot");
    let bytes = std::fs::read(&shot).expect("screenshot file");
    println!("screenshot: {} ({} bytes)", shot.display(), bytes.len());
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    // A blank or truncated page compresses to a few kilobytes; five figures and text do not.
    assert!(bytes.len() > 100_000, "screenshot only {} bytes", bytes.len());
    let decoder = png::Decoder::new(std::io::Cursor::new(&bytes));
    let reader = decoder.read_info().expect("PNG header");
    let info = reader.info();
    assert_eq!(info.width, browser::WINDOW_WIDTH);
    assert!(info.height > 2000, "page height {} px: the figures are not all there", info.height);

    if !keep {
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
#[ignore = "needs chromium (apt-get install chromium)"]
fn a_page_without_the_report_script_is_an_error_not_a_pass() {
    let dir = std::env::temp_dir().join(format!("truepose-report-plain-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let plain = dir.join("plain.html");
    std::fs::write(&plain, "<!DOCTYPE html><title>plain</title><p>no script</p>").expect("write");
    let err = browser::check(&plain).expect_err("a page that does not report must fail");
    assert!(err.to_string().contains("did not report"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
