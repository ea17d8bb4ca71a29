//! A folder of images in natural order, with frame times from a rate or a timestamps file.

use std::path::{Path, PathBuf};

use super::{Frame, FrameSource, SourceError};
use crate::io::image::{list_images, read_gray};

/// Frame times: a constant rate, or a file.
#[derive(Clone, Debug)]
pub enum Timing {
    Fps(f64),
    /// One time in seconds per image, in order (lines "t" or "name t"; `#` comments).
    File(PathBuf),
}

impl Timing {
    /// The one rule for a folder's frame times, for every tool: a timestamps file given, else a
    /// rate given, else `timestamps.txt` in the folder, else 30 frames/s.
    pub fn for_folder(dir: &Path, fps: Option<f64>, timestamps: Option<&Path>) -> Self {
        match (timestamps, fps) {
            (Some(p), _) => Timing::File(p.to_path_buf()),
            (None, Some(f)) => Timing::Fps(f),
            (None, None) if dir.join("timestamps.txt").is_file() => Timing::File(dir.join("timestamps.txt")),
            (None, None) => Timing::Fps(30.0),
        }
    }
}

/// Reads a timestamps file: for each line "t" or "name t".
pub fn read_timestamps(path: &Path) -> Result<Vec<(Option<String>, f64)>, SourceError> {
    let text = std::fs::read_to_string(path).map_err(|e| SourceError::Io(path.to_path_buf(), e))?;
    parse_timestamps(&text).map_err(|TimestampError { line, why }| SourceError::Timestamps {
        path: path.to_path_buf(),
        line,
        why,
    })
}

/// A timestamps file's line that is not a time, or a time that does not increase.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {why}")]
pub struct TimestampError {
    pub line: usize,
    pub why: String,
}

/// Parses timestamps: per line "t" or "name t" (seconds; whitespace or a comma between;
/// `#` starts a comment), strictly increasing and finite. Errors carry the line number.
pub fn parse_timestamps(text: &str) -> Result<Vec<(Option<String>, f64)>, TimestampError> {
    let mut out: Vec<(Option<String>, f64)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let parts: Vec<&str> = line.split(|c: char| c.is_whitespace() || c == ',').filter(|s| !s.is_empty()).collect();
        let (name, t) = match parts.as_slice() {
            [t] => (None, *t),
            [n, t] => (Some(n.to_string()), *t),
            _ => {
                return Err(TimestampError { line: i + 1, why: format!("expected \"t\" or \"name t\", got {line:?}") })
            }
        };
        let t: f64 = t.parse().map_err(|_| TimestampError { line: i + 1, why: format!("{t:?} is not a number") })?;
        if !t.is_finite() {
            return Err(TimestampError { line: i + 1, why: "time is not finite".into() });
        }
        if let Some(&(_, prev)) = out.last() {
            if t <= prev {
                return Err(TimestampError {
                    line: i + 1,
                    why: format!("time {t} does not increase (previous {prev})"),
                });
            }
        }
        out.push((name, t));
    }
    Ok(out)
}

/// A folder of images in natural order.
pub struct ImageFolder {
    dir: PathBuf,
    files: Vec<PathBuf>,
    times: Vec<f64>,
    next: usize,
    size: Option<(u32, u32)>,
}

impl ImageFolder {
    /// Opens `dir`: its images in natural order.
    pub fn open(dir: &Path, timing: &Timing) -> Result<Self, SourceError> {
        let files = list_images(dir)?;
        if files.is_empty() {
            return Err(SourceError::EmptyFolder(dir.to_path_buf()));
        }
        let times = match timing {
            Timing::Fps(fps) => {
                if !(fps.is_finite() && *fps > 0.0) {
                    return Err(SourceError::BadFps(*fps));
                }
                (0..files.len()).map(|k| k as f64 / fps).collect()
            }
            Timing::File(p) => {
                let ts = read_timestamps(p)?;
                let named = ts.iter().any(|(n, _)| n.is_some());
                if named {
                    let map: std::collections::HashMap<String, f64> =
                        ts.iter().filter_map(|(n, t)| n.clone().map(|n| (n, *t))).collect();
                    let mut v = Vec::new();
                    for f in &files {
                        let name = f.file_name().unwrap_or_default().to_string_lossy().to_string();
                        match map.get(&name) {
                            Some(t) => v.push(*t),
                            None => {
                                return Err(SourceError::Timestamps {
                                    path: p.clone(),
                                    line: 0,
                                    why: format!("no time for {name}"),
                                })
                            }
                        }
                    }
                    v
                } else {
                    if ts.len() != files.len() {
                        return Err(SourceError::Timestamps {
                            path: p.clone(),
                            line: ts.len(),
                            why: format!("{} times for {} images", ts.len(), files.len()),
                        });
                    }
                    ts.into_iter().map(|(_, t)| t).collect()
                }
            }
        };
        Ok(Self { dir: dir.to_path_buf(), files, times, next: 0, size: None })
    }

    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

impl FrameSource for ImageFolder {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let Some(path) = self.files.get(self.next).cloned() else { return Ok(None) };
        let k = self.next;
        self.next += 1;
        let label = path.file_name().unwrap_or_default().to_string_lossy().into_owned();
        // One unreadable or odd-sized image is one lost frame, not the end of the run.
        let bad = |why: String| SourceError::BadFrame {
            index: k as u64,
            time_secs: self.times[k],
            label: label.clone(),
            why,
        };
        let img = read_gray(&path).map_err(|e| bad(e.to_string()))?;
        match self.size {
            None => self.size = Some((img.width, img.height)),
            Some((w, h)) if (w, h) != (img.width, img.height) => {
                return Err(bad(SourceError::SizeMismatch {
                    path,
                    got_w: img.width,
                    got_h: img.height,
                    want_w: w,
                    want_h: h,
                }
                .to_string()));
            }
            _ => {}
        }
        Ok(Some(Frame { label, ..Frame::decoded(k as u64, self.times[k], img) }))
    }
    fn len_hint(&self) -> Option<u64> {
        Some(self.files.len() as u64)
    }
    fn describe(&self) -> String {
        format!("image folder {} ({} images)", self.dir.display(), self.files.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_timing_rule_for_every_tool() {
        let dir = std::env::temp_dir().join(format!("vservo-timing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let given = Path::new("/elsewhere/times.txt");
        assert!(matches!(Timing::for_folder(&dir, Some(10.0), Some(given)), Timing::File(p) if p == given));
        assert!(matches!(Timing::for_folder(&dir, None, None), Timing::Fps(f) if f == 30.0));
        std::fs::write(dir.join("timestamps.txt"), "0\n").unwrap();
        assert!(matches!(Timing::for_folder(&dir, None, None), Timing::File(p) if p == dir.join("timestamps.txt")));
        // A rate given wins over the folder's own file.
        assert!(matches!(Timing::for_folder(&dir, Some(12.0), None), Timing::Fps(f) if f == 12.0));
        let _ = std::fs::remove_dir_all(dir);
    }
}
