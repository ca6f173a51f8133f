//! The measurement journal: every measurement of a run is appended as one JSON line,
//! flushed and fsynced, the moment it is taken, so that an interrupted run (a crash, a
//! dropped link, Ctrl-C) resumes where it stopped instead of re-measuring.
//!
//! File layout (JSON lines, UTF-8):
//!
//! ```text
//! {"journal":"reentry","version":1,"run":"calibrate 3f2a…"}
//! {"stage":"a1","name":"A1_00","device":"tracker","p":[..],"angle_deg":-40.0,"failures":0}
//! {"stage":"scan","name":"R1","device":"scanner","p":[..],"pose":{"x":..},"failures":1}
//! ```
//!
//! The first line names the run (a fingerprint of its inputs chosen by the caller): a
//! journal of another run is refused rather than mixed in. A last line without its newline
//! is a write the crash interrupted: it is dropped (and cut from the file). Any other line
//! that does not parse is an input error naming the line. A measurement is identified by
//! `(stage, name)`: a pair recorded twice is refused (naming the line and the point), and
//! [`Journal::check_all_matched`] refuses a record no planned point looked up.
//!
//! A journal is locked (`flock`) while a run has it open: a second process asking for it
//! is refused — a live journal is never mistaken for an interrupted run — and the lock
//! goes with the process, so a killed run's journal resumes.
//!
//! This module stores and finds records; it does not decide what to measure.

use reentry_kinematics::frames::Kuka;
use reentry_metrology::error::{Error, Location, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// The largest journal read back: 256 MiB (a run journals some hundred lines of ~300 B).
pub const MAX_JOURNAL_BYTES: u64 = 256 << 20;

/// Version of the journal format.
pub const VERSION: u32 = 1;

/// Which instrument took a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Device {
    /// The laser tracker (coordinates in {M}).
    Tracker,
    /// The line scanner (coordinates in the tool frame {T}).
    Scanner,
}

/// One journalled measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Workflow stage (e.g. `a1`, `features`, `validate`, `scan`).
    pub stage: String,
    /// Measurement name, unique within its stage.
    pub name: String,
    /// The instrument.
    pub device: Device,
    /// Measured coordinates, mm.
    pub p: [f64; 3],
    /// 1-σ reported by the device, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_mm: Option<f64>,
    /// Commanded joint angle of a sweep stop, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_deg: Option<f64>,
    /// The controller's reported TCP pose in its base when the measurement was taken.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Kuka>,
    /// Failed attempts (e.g. beam breaks) before this measurement succeeded.
    #[serde(default)]
    pub failures: u32,
}

#[derive(Debug, Serialize, Deserialize)]
struct Header {
    journal: String,
    version: u32,
    run: String,
}

/// An open journal: the records read back from disk plus those appended since.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
    records: Vec<Record>,
    index: HashMap<(String, String), usize>,
    resumed: usize,
    /// Line of each resumed record in the file.
    lines: Vec<usize>,
    /// Whether a resumed record was looked up by [`Journal::find`].
    matched: Vec<AtomicBool>,
}

/// Open `path` for reading and writing without truncating it, locked for this process.
fn open_locked(path: &Path) -> Result<File> {
    let file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| Error::io(format!("opening {}", path.display()), e))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(Error::Config(format!(
            "journal {} is in use by another running reentry process (it holds the \
             journal's lock; it is not an interrupted run): wait until it has finished, or \
             write the result elsewhere",
            path.display()
        ))),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(Error::io(format!("locking {}", path.display()), e))
        }
    }
}

impl Journal {
    /// Open the journal at `path` for the run `run`: read back what an earlier,
    /// interrupted attempt of the same run measured, or start a new file. A journal of a
    /// different run is refused.
    pub fn open(path: &Path, run: &str) -> Result<Self> {
        if !path.exists() {
            return Self::create(path, run);
        }
        let mut file = open_locked(path)?;
        let text = crate::fsutil::read_text_from(&mut file, path, MAX_JOURNAL_BYTES)?;
        let mut records = Vec::new();
        let mut good_len = 0usize;
        let mut header_seen = false;
        let mut offset = 0usize;
        for (i, chunk) in text.split_inclusive('\n').enumerate() {
            let line_no = i + 1;
            offset += chunk.len();
            let complete = chunk.ends_with('\n');
            let line = chunk.trim();
            if line.is_empty() {
                if complete {
                    good_len = offset;
                }
                continue;
            }
            if !complete {
                // A torn last write: drop it.
                break;
            }
            let loc = || Location::file(path).at_line(line_no);
            if !header_seen {
                let h: Header = serde_json::from_str(line)
                    .map_err(|e| Error::input(loc(), format!("bad header: {e}")))?;
                if h.journal != "reentry" || h.version != VERSION {
                    return Err(Error::input(
                        loc(),
                        format!("not a reentry journal of version {VERSION}"),
                    ));
                }
                if h.run != run {
                    return Err(Error::Config(format!(
                        "journal {} belongs to another run (`{}`, this is `{run}`): \
                         remove it or start fresh",
                        path.display(),
                        h.run
                    )));
                }
                header_seen = true;
            } else {
                let r: Record = serde_json::from_str(line)
                    .map_err(|e| Error::input(loc(), format!("bad record: {e}")))?;
                records.push((line_no, r));
            }
            good_len = offset;
        }
        if !header_seen {
            drop(file);
            return Self::create(path, run);
        }
        file.set_len(good_len as u64)
            .and_then(|()| file.seek(std::io::SeekFrom::End(0)).map(drop))
            .map_err(|e| Error::io(format!("truncating {}", path.display()), e))?;
        let mut j = Self::empty(path, file);
        for (line_no, r) in records {
            let key = (r.stage.clone(), r.name.clone());
            if let Some(&first) = j.index.get(&key) {
                return Err(Error::input(
                    Location::file(path).at_line(line_no),
                    format!(
                        "point `{}` of stage `{}` is recorded twice (first on line {}): \
                         remove one or start fresh",
                        r.name, r.stage, j.lines[first]
                    ),
                ));
            }
            j.remember(r);
            j.lines.push(line_no);
            j.matched.push(AtomicBool::new(false));
        }
        j.resumed = j.records.len();
        Ok(j)
    }

    fn empty(path: &Path, file: File) -> Self {
        Self {
            path: path.to_path_buf(),
            file,
            records: Vec::new(),
            index: HashMap::new(),
            resumed: 0,
            lines: Vec::new(),
            matched: Vec::new(),
        }
    }

    /// Refuses the journal when a record read back from an earlier attempt matched no
    /// planned point (no [`Journal::find`] of the run looked it up): a renamed or foreign
    /// record. Call it once the stage has looked up every point it plans, before its
    /// result is written; the error names the point and its line.
    pub fn check_all_matched(&self) -> Result<()> {
        for (i, m) in self.matched.iter().enumerate() {
            if !m.load(Ordering::Relaxed) {
                let r = &self.records[i];
                return Err(Error::input(
                    Location::file(&self.path).at_line(self.lines[i]),
                    format!(
                        "point `{}` of stage `{}` is not a point this run plans: \
                         remove the line or start fresh",
                        r.name, r.stage
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Start a new journal at `path` for `run`, replacing any file there.
    pub fn create(path: &Path, run: &str) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| Error::io(format!("creating {}", dir.display()), e))?;
        }
        let file = open_locked(path)?;
        file.set_len(0)
            .map_err(|e| Error::io(format!("creating {}", path.display()), e))?;
        let mut j = Self::empty(path, file);
        let header = Header {
            journal: "reentry".into(),
            version: VERSION,
            run: run.into(),
        };
        let line = serde_json::to_string(&header)
            .map_err(|e| Error::Config(format!("serialising journal header: {e}")))?;
        j.write_line(&line)?;
        Ok(j)
    }

    /// Where the journal lives.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The measurement `(stage, name)`, when already taken.
    pub fn find(&self, stage: &str, name: &str) -> Option<&Record> {
        let &i = self.index.get(&(stage.to_string(), name.to_string()))?;
        if let Some(m) = self.matched.get(i) {
            m.store(true, Ordering::Relaxed);
        }
        self.records.get(i)
    }

    /// Every record, in the order taken.
    pub fn records(&self) -> &[Record] {
        &self.records
    }

    /// How many records were read back from an earlier attempt.
    pub fn resumed(&self) -> usize {
        self.resumed
    }

    /// Append a measurement: written, flushed and synced before this returns.
    pub fn append(&mut self, r: Record) -> Result<()> {
        let line = serde_json::to_string(&r)
            .map_err(|e| Error::Config(format!("serialising journal record: {e}")))?;
        self.write_line(&line)?;
        self.remember(r);
        Ok(())
    }

    fn remember(&mut self, r: Record) {
        let key = (r.stage.clone(), r.name.clone());
        if self.index.contains_key(&key) {
            return;
        }
        self.index.insert(key, self.records.len());
        self.records.push(r);
    }

    fn write_line(&mut self, line: &str) -> Result<()> {
        let ctx = || format!("appending to {}", self.path.display());
        let mut buf = Vec::with_capacity(line.len() + 1);
        buf.extend_from_slice(line.as_bytes());
        buf.push(b'\n');
        self.file
            .write_all(&buf)
            .and_then(|()| self.file.flush())
            .and_then(|()| self.file.sync_data())
            .map_err(|e| Error::io(ctx(), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(stage: &str, name: &str, x: f64) -> Record {
        Record {
            stage: stage.into(),
            name: name.into(),
            device: Device::Tracker,
            p: [x, 2.0, 3.0],
            sigma_mm: Some(0.01),
            angle_deg: Some(-40.0),
            pose: None,
            failures: 0,
        }
    }

    #[test]
    fn resumes_and_drops_a_torn_last_line() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
        let p = dir.path().join("j.jsonl");
        {
            let mut j = Journal::open(&p, "run-1")?;
            assert_eq!(j.resumed(), 0);
            j.append(rec("a1", "A1_00", 1.0))?;
            j.append(rec("a1", "A1_01", 1.5))?;
        }
        // A crash in the middle of the third write.
        let mut f = OpenOptions::new()
            .append(true)
            .open(&p)
            .map_err(|e| Error::io("open", e))?;
        f.write_all(b"{\"stage\":\"a1\",\"name\":\"A1_0")
            .map_err(|e| Error::io("write", e))?;
        drop(f);
        let mut j = Journal::open(&p, "run-1")?;
        assert_eq!(j.resumed(), 2);
        assert_eq!(j.find("a1", "A1_01").map(|r| r.p[0]), Some(1.5));
        assert!(j.find("a1", "A1_02").is_none());
        j.append(rec("a1", "A1_02", 2.0))?;
        drop(j);
        let j = Journal::open(&p, "run-1")?;
        assert_eq!(j.records().len(), 3);
        assert_eq!(j.records()[2], rec("a1", "A1_02", 2.0));
        Ok(())
    }

    #[test]
    fn refuses_another_runs_journal_and_bad_lines() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
        let p = dir.path().join("j.jsonl");
        Journal::open(&p, "run-1")?.append(rec("a1", "A1_00", 1.0))?;
        let e = Journal::open(&p, "run-2").err().map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("another run")));
        let mut text = std::fs::read_to_string(&p).map_err(|e| Error::io("read", e))?;
        text.push_str("not json\n");
        std::fs::write(&p, text).map_err(|e| Error::io("write", e))?;
        let e = Journal::open(&p, "run-1").err().map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("j.jsonl:3")), "line named");
        // Starting fresh replaces it.
        let j = Journal::create(&p, "run-2")?;
        assert_eq!(j.records().len(), 0);
        Ok(())
    }
}
