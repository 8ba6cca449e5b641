//! Checking that a report page renders in a real browser: headless Chromium, with no system
//! fonts (fontconfig pointed at a `fonts.conf` with no font directory), so that a page passes
//! only if it carries its own font. The page's script (see `render_page`) writes what it sees
//! into `<body data-tp-…>`; the browser's `--dump-dom` output is parsed for it.
//!
//! Each call uses a fresh temporary profile and fontconfig directory, runs the browser in its
//! own process group, and kills that group after [`TIMEOUT`]: a call never hangs.
//!
//! With no font at all on the system, Chromium (seen with 156) fails a web font whose text it
//! lays out before the font is decoded; the page therefore holds its layout back until its font
//! is ready (see `page.rs`). A standalone SVG file cannot do that, so opened directly in such a
//! browser its text stays blank; with any one font installed it loads the embedded font.

use std::ffi::OsString;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::ReportError;

/// How long one browser run may take before it is killed.
pub const TIMEOUT: Duration = Duration::from_secs(60);

/// Virtual time the browser lets the page run (loading, fonts, the report script), ms.
const VIRTUAL_TIME_BUDGET_MS: u32 = 5000;

/// Width of the browser window, CSS px (the screenshot's width).
pub const WINDOW_WIDTH: u32 = 1200;

/// The tallest screenshot taken, CSS px.
const MAX_SCREENSHOT_HEIGHT: u32 = 16_384;

/// Browser binaries looked for on `PATH` when `$CHROMIUM` is not set, in order.
const BROWSER_NAMES: [&str; 3] = ["chromium", "chromium-browser", "google-chrome"];

/// What a page reports about itself once loaded in the browser.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RenderCheck {
    /// Figures on the page (`figure.tp-figure`).
    pub figures: usize,
    /// Figures whose image has a non-zero size and drawn content (an `<img>`: loaded, with a
    /// non-zero natural width).
    pub figures_rendered: usize,
    /// The bundled font loaded, and text measured in it has the font's own metrics (so text is
    /// drawn in it, not in a fallback).
    pub font_loaded: bool,
    /// The page's `<title>`.
    pub title: String,
}

/// Opens `html` in headless Chromium (binary from $CHROMIUM, else `chromium`, else `chromium-browser`, else `google-chrome`) with NO system fonts available (a FONTCONFIG_FILE pointing to a fonts.conf with no `<dir>` in a temp directory) and returns what the page reports about itself; Err with a clear message when no browser is found or it fails.
///
/// # Errors
/// [`ReportError::BrowserNotFound`]; [`ReportError::Browser`] when it fails or the page does
/// not report (not a truepose page, or its script did not run); [`ReportError::BrowserTimeout`]
/// after [`TIMEOUT`]; [`ReportError::Io`] for the page path or the temporary directory.
pub fn check(html: &Path) -> Result<RenderCheck, ReportError> {
    let browser = find_browser()?;
    let page = absolute_existing(html)?;
    let dom = dump_dom(&browser, &page)?;
    parse_check(&dom).ok_or_else(|| ReportError::Browser {
        browser: browser.clone(),
        page: page.clone(),
        message: "the page did not report about itself (no data-tp-figures on <body>: not a \
                  truepose report page, or its script did not run)"
            .to_owned(),
    })
}

/// Same browser, a screenshot PNG of the page (full width 1200).
///
/// The page is shown [`WINDOW_WIDTH`] px wide and as tall as it reports itself (a page that
/// does not report gets 2000 px); `png` is overwritten.
///
/// # Errors
/// As [`check`], and [`ReportError::Browser`] when no screenshot was written.
pub fn screenshot(html: &Path, png: &Path) -> Result<(), ReportError> {
    let browser = find_browser()?;
    let page = absolute_existing(html)?;
    let dom = dump_dom(&browser, &page)?;
    let height = body_attr(&dom, "data-tp-height")
        .and_then(|h| h.parse::<u32>().ok())
        .unwrap_or(2000)
        .clamp(100, MAX_SCREENSHOT_HEIGHT);
    let out = std::path::absolute(png).map_err(|source| ReportError::Io {
        path: png.to_owned(),
        action: "resolving",
        source,
    })?;
    match std::fs::remove_file(&out) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(ReportError::Io { path: out, action: "replacing", source: e });
        }
        _ => {}
    }
    let mut arg = OsString::from("--screenshot=");
    arg.push(&out);
    run(&browser, &page, &[arg, OsString::from(format!("--window-size={WINDOW_WIDTH},{height}"))])?;
    match std::fs::metadata(&out) {
        Ok(m) if m.len() > 0 => Ok(()),
        _ => Err(ReportError::Browser {
            browser,
            page,
            message: format!("no screenshot was written to {}", out.display()),
        }),
    }
}

/// The browser binary: `$CHROMIUM` (a path, or a name looked up on `PATH`), else the first of
/// [`BROWSER_NAMES`] on `PATH`. A `$CHROMIUM` that is not found is an error, not a fallback.
fn find_browser() -> Result<PathBuf, ReportError> {
    if let Some(v) = std::env::var_os("CHROMIUM").filter(|v| !v.is_empty()) {
        let p = PathBuf::from(&v);
        let found = if p.components().count() > 1 { is_executable(&p).then_some(p) } else { on_path(&v) };
        return found
            .ok_or_else(|| ReportError::BrowserNotFound { tried: format!("$CHROMIUM = {}", v.to_string_lossy()) });
    }
    BROWSER_NAMES.iter().find_map(|name| on_path(name.as_ref())).ok_or_else(|| ReportError::BrowserNotFound {
        tried: format!("$CHROMIUM unset, {} on PATH", BROWSER_NAMES.join(", ")),
    })
}

fn on_path(name: &std::ffi::OsStr) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|dir| dir.join(name)).find(|p| is_executable(p))
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

fn absolute_existing(html: &Path) -> Result<PathBuf, ReportError> {
    std::fs::canonicalize(html).map_err(|source| ReportError::Io {
        path: html.to_owned(),
        action: "opening the page",
        source,
    })
}

/// `file://` URL of an absolute path, percent-encoding every byte but unreserved ones and `/`.
fn file_url(path: &Path) -> String {
    use std::os::unix::ffi::OsStrExt;
    let mut url = String::from("file://");
    for &b in path.as_os_str().as_bytes() {
        if b.is_ascii_alphanumeric() || b"-._~/".contains(&b) {
            url.push(char::from(b));
        } else {
            url.push_str(&format!("%{b:02X}"));
        }
    }
    url
}

fn dump_dom(browser: &Path, page: &Path) -> Result<String, ReportError> {
    let stdout = run(
        browser,
        page,
        &[OsString::from("--dump-dom"), OsString::from(format!("--window-size={WINDOW_WIDTH},900"))],
    )?;
    Ok(String::from_utf8_lossy(&stdout).into_owned())
}

/// A per-call temporary directory, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> Result<Self, ReportError> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
        let dir = std::env::temp_dir().join(format!(
            "truepose-browser-{}-{nanos}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir(&dir).map_err(|source| ReportError::Io {
            path: dir.clone(),
            action: "creating",
            source,
        })?;
        Ok(Self(dir))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        // Best effort: a browser helper may still be writing into its profile.
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the browser headless on `page` with `extra` arguments; returns its stdout.
fn run(browser: &Path, page: &Path, extra: &[OsString]) -> Result<Vec<u8>, ReportError> {
    use std::os::unix::process::CommandExt;

    let tmp = TempDir::new()?;
    let conf = tmp.0.join("fonts.conf");
    // Fontconfig with no <dir>: not a single font is available but those a page brings.
    let conf_text = format!(
        "<?xml version=\"1.0\"?>\n<!DOCTYPE fontconfig SYSTEM \"fonts.dtd\">\n<fontconfig>\n\
         <cachedir>{}</cachedir>\n</fontconfig>\n",
        crate::escape::escape(&tmp.0.join("fontconfig-cache").to_string_lossy())
    );
    std::fs::write(&conf, conf_text).map_err(|source| ReportError::Io {
        path: conf.clone(),
        action: "writing",
        source,
    })?;
    let browser_error =
        |message: String| ReportError::Browser { browser: browser.to_owned(), page: page.to_owned(), message };
    let mut profile = OsString::from("--user-data-dir=");
    profile.push(tmp.0.join("profile"));
    let mut child = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--mute-audio",
            "--hide-scrollbars",
            "--force-device-scale-factor=1",
        ])
        .arg(profile)
        .arg(format!("--virtual-time-budget={VIRTUAL_TIME_BUDGET_MS}"))
        .args(extra)
        .arg(file_url(page))
        .env("FONTCONFIG_FILE", &conf)
        .env("HOME", &tmp.0)
        .env("XDG_CONFIG_HOME", tmp.0.join("config"))
        .env("XDG_CACHE_HOME", tmp.0.join("cache"))
        .current_dir(&tmp.0)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .map_err(|e| browser_error(format!("could not start it: {e}")))?;
    let group = rustix::process::Pid::from_child(&child);

    // Readers on threads, so that a full pipe never blocks the browser; results by channel, so
    // that a helper process holding a pipe open never blocks us.
    let (tx, rx) = mpsc::channel::<(bool, Vec<u8>)>();
    for (is_stdout, stream) in [
        (true, child.stdout.take().map(|s| Box::new(s) as Box<dyn Read + Send>)),
        (false, child.stderr.take().map(|s| Box::new(s) as Box<dyn Read + Send>)),
    ] {
        if let Some(mut stream) = stream {
            let tx = tx.clone();
            std::thread::spawn(move || {
                let mut buf = Vec::new();
                let _ = stream.read_to_end(&mut buf);
                let _ = tx.send((is_stdout, buf));
            });
        }
    }
    drop(tx);

    let deadline = Instant::now() + TIMEOUT;
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) if Instant::now() >= deadline => break None,
            Ok(None) => std::thread::sleep(Duration::from_millis(25)),
            Err(e) => {
                let _ = rustix::process::kill_process_group(group, rustix::process::Signal::KILL);
                let _ = child.wait();
                return Err(browser_error(format!("waiting for it failed: {e}")));
            }
        }
    };
    // The browser's helpers share its process group: none outlives the call.
    let _ = rustix::process::kill_process_group(group, rustix::process::Signal::KILL);
    let Some(status) = status else {
        let _ = child.wait();
        return Err(ReportError::BrowserTimeout {
            browser: browser.to_owned(),
            page: page.to_owned(),
            seconds: TIMEOUT.as_secs(),
        });
    };
    let (mut stdout, mut stderr) = (Vec::new(), Vec::new());
    let read_deadline = Instant::now() + Duration::from_secs(5);
    for _ in 0..2 {
        let left = read_deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok((true, b)) => stdout = b,
            Ok((false, b)) => stderr = b,
            Err(_) => break,
        }
    }
    if !status.success() {
        return Err(browser_error(format!("it exited with {status}; stderr ends: {}", tail(&stderr))));
    }
    Ok(stdout)
}

/// The last lines of a browser's stderr (at most ~1500 bytes), for an error message.
fn tail(stderr: &[u8]) -> String {
    let text = String::from_utf8_lossy(stderr);
    let text = text.trim();
    if text.is_empty() {
        return "(nothing)".to_owned();
    }
    let start = text.len().saturating_sub(1500);
    let start = (start..text.len()).find(|i| text.is_char_boundary(*i)).unwrap_or(0);
    text[start..].to_owned()
}

/// The value of attribute `name` on the `<body>` tag of a serialised DOM.
fn body_attr(dom: &str, name: &str) -> Option<String> {
    let start = dom.find("<body")?;
    let end = start + dom[start..].find('>')?;
    let tag = &dom[start..end];
    let key = format!(" {name}=\"");
    let at = tag.find(&key)? + key.len();
    let len = tag[at..].find('"')?;
    Some(unescape(&tag[at..at + len]))
}

fn parse_check(dom: &str) -> Option<RenderCheck> {
    let figures = body_attr(dom, "data-tp-figures")?.parse().ok()?;
    let figures_rendered = body_attr(dom, "data-tp-rendered")?.parse().ok()?;
    let font_loaded = body_attr(dom, "data-tp-font")? == "true";
    let title = dom
        .find("<title>")
        .and_then(|s| {
            let s = s + "<title>".len();
            dom[s..].find("</title>").map(|e| unescape(&dom[s..s + e]))
        })
        .unwrap_or_default();
    Some(RenderCheck { figures, figures_rendered, font_loaded, title })
}

/// Undoes the character references a DOM serialiser writes.
fn unescape(text: &str) -> String {
    text.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&#39;", "'")
        .replace("&nbsp;", "\u{a0}")
        .replace("&amp;", "&")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_what_the_page_reports() {
        let dom = "<html><head><title>Calibration &amp; check &lt;1&gt;</title></head>\
                   <body data-tp-figures=\"5\" data-tp-rendered=\"4\" data-tp-font=\"true\" \
                   data-tp-height=\"3120\"><main></main></body></html>";
        let check = parse_check(dom).expect("report");
        assert_eq!(
            check,
            RenderCheck {
                figures: 5,
                figures_rendered: 4,
                font_loaded: true,
                title: "Calibration & check <1>".to_owned()
            }
        );
        assert_eq!(body_attr(dom, "data-tp-height").as_deref(), Some("3120"));
        assert_eq!(parse_check("<html><body><p>x</p></body></html>"), None);
        let no_font = dom.replace("data-tp-font=\"true\"", "data-tp-font=\"false\"");
        assert!(!parse_check(&no_font).expect("report").font_loaded);
    }

    #[test]
    fn file_urls_are_percent_encoded() {
        assert_eq!(file_url(Path::new("/tmp/a b/r#1/ü.html")), "file:///tmp/a%20b/r%231/%C3%BC.html");
    }

    #[test]
    fn stderr_tail_is_bounded_and_char_safe() {
        let long = "é".repeat(2000);
        let t = tail(long.as_bytes());
        assert!(t.len() <= 1501 && t.chars().all(|c| c == 'é'));
        assert_eq!(tail(b"  \n"), "(nothing)");
    }
}
