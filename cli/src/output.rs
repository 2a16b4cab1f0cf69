//! Output files that are complete or absent: each is written to a temporary file beside its
//! destination and renamed over it only when complete, so an error, a full disk or Ctrl-C
//! never leaves a half-written file under the name the user asked for. `-` is standard
//! output.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Where an output goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// Standard output (`-`).
    Stdout,
    /// A file, replaced atomically.
    File(PathBuf),
}

impl Target {
    /// `-` is standard output, anything else a file.
    pub fn parse(p: &Path) -> Target {
        if p == Path::new("-") {
            Target::Stdout
        } else {
            Target::File(p.to_path_buf())
        }
    }

    /// How to name it in a message.
    pub fn describe(&self) -> String {
        match self {
            Target::Stdout => "standard output".into(),
            Target::File(p) => p.display().to_string(),
        }
    }
}

/// An output being written; [`Output::commit`] makes it visible under its name.
pub struct Output {
    target: Target,
    temp: Option<PathBuf>,
    w: BufWriter<Box<dyn Write>>,
}

impl Output {
    /// Starts writing `target` (for a file: a temporary file in the same directory, so the
    /// final rename cannot cross file systems).
    pub fn create(target: &Target) -> anyhow::Result<Output> {
        let (temp, w): (Option<PathBuf>, Box<dyn Write>) = match target {
            Target::Stdout => (None, Box::new(io::stdout())),
            // a device or a pipe (/dev/null, /dev/full, a FIFO) is written in place: a rename
            // would replace the device node with a regular file
            Target::File(p) if std::fs::metadata(p).is_ok_and(|m| !m.is_file()) => {
                let f = std::fs::OpenOptions::new()
                    .write(true)
                    .open(p)
                    .map_err(|e| anyhow::anyhow!("{}: cannot open: {}", p.display(), plain(&e)))?;
                (None, Box::new(f))
            }
            Target::File(p) => {
                let temp = temp_path(p);
                let f = File::create(&temp).map_err(|e| {
                    anyhow::anyhow!("{}: cannot create: {}", p.display(), plain(&e))
                })?;
                (Some(temp), Box::new(f))
            }
        };
        Ok(Output {
            target: target.clone(),
            temp,
            w: BufWriter::with_capacity(1 << 16, w),
        })
    }

    /// The writer.
    pub fn writer(&mut self) -> &mut impl Write {
        &mut self.w
    }

    /// The error of a failed write, as a sentence naming the output.
    pub fn write_error(&self, e: &io::Error) -> anyhow::Error {
        anyhow::anyhow!("{}: cannot write: {}", self.target.describe(), plain(e))
    }

    /// Flushes and renames the temporary file to its name.
    pub fn commit(mut self) -> anyhow::Result<()> {
        if let Err(e) = self.w.flush() {
            return Err(self.write_error(&e));
        }
        if let (Some(temp), Target::File(p)) = (self.temp.take(), &self.target) {
            std::fs::rename(&temp, p).map_err(|e| {
                let _ = std::fs::remove_file(&temp);
                anyhow::anyhow!("{}: cannot write: {}", p.display(), plain(&e))
            })?;
        }
        Ok(())
    }
}

impl std::fmt::Debug for Output {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Output")
            .field("target", &self.target)
            .field("temp", &self.temp)
            .finish_non_exhaustive()
    }
}

impl Drop for Output {
    fn drop(&mut self) {
        // not committed: the destination keeps what it had, the partial file goes
        if let Some(temp) = self.temp.take() {
            let _ = std::fs::remove_file(temp);
        }
    }
}

/// `dir/.name.partial-PID` for `dir/name`.
fn temp_path(p: &Path) -> PathBuf {
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    p.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

/// An I/O error's message without Rust's "(os error N)" suffix.
pub fn plain(e: &io::Error) -> String {
    let s = e.to_string();
    match s.find(" (os error") {
        Some(i) => s[..i].to_string(),
        None => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ofpid-output-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write_all(target: &Target, text: &str) -> anyhow::Result<()> {
        let mut out = Output::create(target)?;
        if let Err(e) = out.writer().write_all(text.as_bytes()) {
            return Err(out.write_error(&e));
        }
        out.commit()
    }

    #[test]
    fn a_file_appears_only_when_committed() {
        let d = scratch("commit");
        let p = d.join("a.csv");
        std::fs::write(&p, "old\n").unwrap();
        let mut out = Output::create(&Target::File(p.clone())).unwrap();
        out.writer().write_all(b"new\n").unwrap();
        // while writing, the destination is untouched
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old\n");
        out.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new\n");
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            1,
            "no temporary file left"
        );
    }

    #[test]
    fn an_abandoned_output_leaves_nothing() {
        let d = scratch("drop");
        let p = d.join("b.csv");
        let mut out = Output::create(&Target::File(p.clone())).unwrap();
        out.writer().write_all(b"half a row").unwrap();
        drop(out);
        assert!(!p.exists());
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 0);
    }

    #[test]
    fn errors_are_sentences() {
        let e = Output::create(&Target::File("/nonexistent/dir/c.csv".into()))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "/nonexistent/dir/c.csv: cannot create: No such file or directory"
        );
        if Path::new("/dev/full").exists() {
            // a full disk is found at the latest when the data is flushed; the device is
            // written in place (never replaced by a renamed file)
            let e = write_all(&Target::File("/dev/full".into()), &"x".repeat(1 << 17))
                .unwrap_err()
                .to_string();
            assert!(
                e.starts_with("/dev/full: cannot write: No space left"),
                "{e}"
            );
            let m = std::fs::metadata("/dev/full").unwrap();
            assert!(!m.is_file(), "/dev/full is still a device");
        }
        assert_eq!(Target::parse(Path::new("-")), Target::Stdout);
    }
}
