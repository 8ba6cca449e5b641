//! Output paths, checked before any work: an output never destroys an input, and never replaces
//! anything but a regular file.
//!
//! - An output that names an input of the command (the same canonical path, or the same file
//!   through a hard link) is refused.
//! - An existing output must be a regular file. A symbolic link is followed: the file it points to
//!   is what gets replaced (atomically), and the link stays; a link to anything but a regular file
//!   (or a dangling one) is refused. FIFOs, devices, sockets and directories are refused.
//! - The directory must exist.

use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};

/// Why an output path was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The output is one of the command's inputs.
    #[error("{out}: is also the input {input} of this command; it would be destroyed (choose another output)")]
    IsInput {
        /// The output as given.
        out: PathBuf,
        /// The input as given.
        input: PathBuf,
    },
    /// Two outputs of one command are the same file.
    #[error("{out}: is also the output {other} of this command")]
    Twice {
        /// The output as given.
        out: PathBuf,
        /// The other output.
        other: PathBuf,
    },
    /// The output exists and is not a regular file (or a link to one).
    #[error("{out}: exists and is {what}, not a regular file; nothing written")]
    NotRegular {
        /// The output as given.
        out: PathBuf,
        /// What it is.
        what: &'static str,
    },
    /// The output's directory does not exist.
    #[error("{out}: the directory {dir} does not exist")]
    NoDirectory {
        /// The output as given.
        out: PathBuf,
        /// The directory.
        dir: PathBuf,
    },
    /// The output has no file name.
    #[error("{0}: not a file name")]
    NoName(PathBuf),
    /// The file system refused to tell.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

fn kind(ft: std::fs::FileType) -> &'static str {
    if ft.is_dir() {
        "a directory"
    } else if ft.is_fifo() {
        "a FIFO"
    } else if ft.is_char_device() {
        "a character device"
    } else if ft.is_block_device() {
        "a block device"
    } else if ft.is_socket() {
        "a socket"
    } else if ft.is_symlink() {
        "a symbolic link"
    } else {
        "not a regular file"
    }
}

/// Where `out` will really be written (a symbolic link resolved to its regular file), after the
/// checks above against `inputs` (paths that may or may not exist; those that do not are skipped).
pub fn check_output(out: &Path, inputs: &[&Path]) -> Result<PathBuf, OutputError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| OutputError::Io { path, source }
    };
    let name = out.file_name().ok_or_else(|| OutputError::NoName(out.to_owned()))?;
    let dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let resolved = match std::fs::symlink_metadata(out) {
        Ok(m) if m.file_type().is_symlink() => match std::fs::metadata(out) {
            Ok(t) if t.is_file() => std::fs::canonicalize(out).map_err(io(out))?,
            Ok(t) => return Err(OutputError::NotRegular { out: out.to_owned(), what: kind(t.file_type()) }),
            Err(_) => return Err(OutputError::NotRegular { out: out.to_owned(), what: "a dangling symbolic link" }),
        },
        Ok(m) if m.is_file() => std::fs::canonicalize(out).map_err(io(out))?,
        Ok(m) => return Err(OutputError::NotRegular { out: out.to_owned(), what: kind(m.file_type()) }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let d = std::fs::canonicalize(&dir).map_err(|_| OutputError::NoDirectory { out: out.to_owned(), dir })?;
            d.join(name)
        }
        Err(e) => return Err(OutputError::Io { path: out.to_owned(), source: e }),
    };
    let out_id = std::fs::metadata(&resolved).ok().map(|m| (m.dev(), m.ino()));
    for input in inputs {
        let Ok(canon) = std::fs::canonicalize(input) else { continue };
        let same_inode = out_id.is_some() && std::fs::metadata(&canon).ok().map(|m| (m.dev(), m.ino())) == out_id;
        if canon == resolved || same_inode {
            return Err(OutputError::IsInput { out: out.to_owned(), input: input.to_path_buf() });
        }
    }
    Ok(resolved)
}

/// [`check_output`] for several outputs of one command: each against the inputs and against the
/// others. Returns the resolved paths in order.
pub fn check_outputs(outs: &[&Path], inputs: &[&Path]) -> Result<Vec<PathBuf>, OutputError> {
    let mut resolved: Vec<PathBuf> = Vec::with_capacity(outs.len());
    for (i, out) in outs.iter().enumerate() {
        let r = check_output(out, inputs)?;
        if let Some(j) = resolved.iter().position(|p| *p == r) {
            return Err(OutputError::Twice { out: out.to_path_buf(), other: outs[j].to_path_buf() });
        }
        debug_assert_eq!(resolved.len(), i);
        resolved.push(r);
    }
    Ok(resolved)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("truepose-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_output_that_is_an_input_is_refused_by_any_name() {
        let d = dir("input");
        let m = d.join("m.csv");
        std::fs::write(&m, "x").unwrap();
        assert!(matches!(check_output(&m, &[&m]), Err(OutputError::IsInput { .. })));
        // Through `..`, a symbolic link and a hard link.
        let sub = d.join("sub");
        std::fs::create_dir_all(&sub).unwrap();
        assert!(matches!(check_output(&sub.join("../m.csv"), &[&m]), Err(OutputError::IsInput { .. })));
        std::os::unix::fs::symlink(&m, d.join("link.csv")).unwrap();
        assert!(matches!(check_output(&d.join("link.csv"), &[&m]), Err(OutputError::IsInput { .. })));
        std::fs::hard_link(&m, d.join("hard.csv")).unwrap();
        assert!(matches!(check_output(&d.join("hard.csv"), &[&m]), Err(OutputError::IsInput { .. })));
        // Another file is fine; a new one too.
        assert!(check_output(&d.join("new.csv"), &[&m]).is_ok());
        assert!(matches!(check_outputs(&[&d.join("a"), &d.join("a")], &[]), Err(OutputError::Twice { .. })));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn only_regular_files_are_replaced_and_links_are_followed() {
        let d = dir("kinds");
        assert!(matches!(check_output(&d, &[]), Err(OutputError::NotRegular { what: "a directory", .. })));
        assert!(matches!(
            check_output(Path::new("/dev/null"), &[]),
            Err(OutputError::NotRegular { what: "a character device", .. })
        ));
        let fifo = d.join("fifo");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        assert!(matches!(check_output(&fifo, &[]), Err(OutputError::NotRegular { what: "a FIFO", .. })));
        let target = d.join("target.json");
        std::fs::write(&target, "old").unwrap();
        std::os::unix::fs::symlink(&target, d.join("link.json")).unwrap();
        assert_eq!(check_output(&d.join("link.json"), &[]).unwrap(), std::fs::canonicalize(&target).unwrap());
        std::os::unix::fs::symlink(d.join("nowhere"), d.join("dangling")).unwrap();
        assert!(matches!(check_output(&d.join("dangling"), &[]), Err(OutputError::NotRegular { .. })));
        assert!(matches!(check_output(&d.join("no/such/dir/x"), &[]), Err(OutputError::NoDirectory { .. })));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
