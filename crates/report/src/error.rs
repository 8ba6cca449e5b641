//! The one error type of the crate: what went wrong rendering a figure or a page, or checking a
//! page in a browser. Each variant names the figure (by id) or the file it concerns.

use std::path::PathBuf;

/// Why a figure, a page or a browser check could not be produced.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// A figure id that is not a file stem of 1 to 64 characters from `[a-z0-9_-]`.
    #[error("figure id {id:?} is not a file stem of 1 to 64 characters from [a-z0-9_-]")]
    InvalidId {
        /// The id as given.
        id: String,
    },
    /// Two figures of one page share an id (their files would overwrite each other).
    #[error("figure id {id:?} is used by more than one figure of the page")]
    DuplicateId {
        /// The repeated id.
        id: String,
    },
    /// A chart whose data does not have the chart's shape (for example a bar series with more or
    /// fewer values than there are categories, a heatmap row of the wrong length, zero bins).
    #[error("figure {id:?}: {reason}")]
    InvalidChart {
        /// The figure's id.
        id: String,
        /// What is wrong, naming the series or row.
        reason: String,
    },
    /// An image size outside what can be laid out or allocated.
    #[error("figure {id:?}: size {width}×{height} px is outside {min_width}..={max}×{min_height}..={max}")]
    InvalidSize {
        /// The figure's id.
        id: String,
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
        /// Smallest width that is laid out.
        min_width: u32,
        /// Smallest height that is laid out.
        min_height: u32,
        /// Largest width or height.
        max: u32,
    },
    /// The bundled font could not be parsed or registered with plotters.
    #[error("the bundled font (assets/TrueposeSans.ttf) could not be loaded")]
    Font,
    /// plotters failed while drawing.
    #[error("figure {id:?}: drawing failed: {message}")]
    Draw {
        /// The figure's id.
        id: String,
        /// plotters' message.
        message: String,
    },
    /// The PNG encoder failed.
    #[error("figure {id:?}: PNG encoding failed: {message}")]
    Png {
        /// The figure's id.
        id: String,
        /// The encoder's message.
        message: String,
    },
    /// No browser binary was found.
    #[error(
        "no headless browser found (tried {tried}); install one (apt-get install chromium) or set CHROMIUM to its path"
    )]
    BrowserNotFound {
        /// The names and paths looked for.
        tried: String,
    },
    /// The browser ran but failed, or its output did not carry the page's report.
    #[error("browser {browser} on {page}: {message}")]
    Browser {
        /// The browser binary.
        browser: PathBuf,
        /// The page it was given.
        page: PathBuf,
        /// What went wrong, with the end of the browser's stderr when there is one.
        message: String,
    },
    /// The browser did not finish in time and was killed.
    #[error("browser {browser} on {page}: no result after {seconds} s, killed")]
    BrowserTimeout {
        /// The browser binary.
        browser: PathBuf,
        /// The page it was given.
        page: PathBuf,
        /// The time limit in seconds.
        seconds: u64,
    },
    /// A file or directory operation failed.
    #[error("{path}: {action}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was being done ("creating", "reading", …).
        action: &'static str,
        /// The operating system's error.
        source: std::io::Error,
    },
}
