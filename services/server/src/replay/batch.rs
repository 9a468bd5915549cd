//! `holoplan replay` over a corpus: the files and directories named on the command line
//! expanded to recordings, replayed in parallel on a bounded number of worker threads, one
//! result per file in a stable order, a summary, and the same as JSON.
//!
//! Contract:
//! * A directory stands for every `*.mcap` file under it (recursively, in path order; symbolic
//!   links to directories are not followed, so a link cycle cannot loop). A directory holding
//!   none is an error result of its own: a mistyped corpus path never passes as "nothing
//!   failed".
//! * At most `jobs` files replay at once (each on its own paused-clock runtime, so a replay's
//!   answers do not depend on the others); results come back in input order, whatever order
//!   the workers finish in.
//! * Each file ends as exactly one [`Outcome`]: OK, MISMATCH, REFUSED (this build does not
//!   replay it: [`super::Refusal`]), ERROR (unreadable, lossy, a bad record), or UPDATED with
//!   `--update`. [`Tally::all_ok`] is what the exit code reflects.

use std::{
    path::{Path, PathBuf},
    sync::{
        atomic::{AtomicUsize, Ordering},
        mpsc,
    },
};

use holoplan_recorder::Mismatch;

use super::{
    ReplayMode, ReplayReport,
    error::{Refusal, ReplayError},
    mismatch_line,
};

/// What to do with each file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Replay and compare, in this mode.
    Replay(ReplayMode),
    /// Rewrite the file with what this build answers (`--update`).
    Update,
}

/// How one file ended.
#[derive(Debug)]
pub enum Outcome {
    /// Every call reproduced its recording.
    Ok(ReplayReport),
    /// At least one call differs.
    Mismatch(ReplayReport),
    /// Rewritten by `--update`.
    Updated(ReplayReport),
    /// This build does not replay the recording.
    Refused(Refusal),
    /// The file could not be replayed.
    Error(ReplayError),
}

impl Outcome {
    /// The result kind as printed: `OK`, `MISMATCH`, `UPDATED`, `REFUSED` or `ERROR`.
    pub fn label(&self) -> &'static str {
        match self {
            Self::Ok(_) => "OK",
            Self::Mismatch(_) => "MISMATCH",
            Self::Updated(_) => "UPDATED",
            Self::Refused(_) => "REFUSED",
            Self::Error(_) => "ERROR",
        }
    }

    fn of(action: Action, result: Result<ReplayReport, ReplayError>) -> Self {
        match result {
            Ok(report) if action == Action::Update => Self::Updated(report),
            Ok(report) if report.is_ok() => Self::Ok(report),
            Ok(report) => Self::Mismatch(report),
            Err(ReplayError::Refused(refusal)) => Self::Refused(refusal),
            Err(e) => Self::Error(e),
        }
    }
}

/// One file's result.
#[derive(Debug)]
pub struct FileResult {
    /// The file (or the directory that held no recording).
    pub path: PathBuf,
    /// How it ended.
    pub outcome: Outcome,
}

impl FileResult {
    /// The text report: `OK FILE: 9 calls`, `MISMATCH FILE: call 8 ...`, `REFUSED FILE: why`,
    /// `ERROR FILE: why`; with several differing calls (`--diff`), one indented line per call
    /// after the first line.
    pub fn lines(&self) -> Vec<String> {
        let shown = self.path.display();
        let label = self.outcome.label();
        match &self.outcome {
            Outcome::Ok(report) | Outcome::Updated(report) => {
                vec![format!("{label} {shown}: {} calls", report.calls)]
            }
            Outcome::Mismatch(report) if report.mismatches.len() > 1 => {
                let mut lines = vec![format!(
                    "{label} {shown}: {} differing calls of {}",
                    report.mismatches.len(),
                    report.calls
                )];
                lines.extend(
                    report
                        .mismatches
                        .iter()
                        .map(|m| format!("  {}", mismatch_line(m))),
                );
                lines
            }
            Outcome::Mismatch(report) => vec![format!("{label} {shown}: {report}")],
            Outcome::Refused(refusal) => vec![format!("{label} {shown}: {refusal}")],
            Outcome::Error(e) => vec![format!("{label} {shown}: {e}")],
        }
    }

    /// The JSON result: `{"file", "result", ...}` with `calls`, `responses` and `differences`
    /// for a replayed file, `refusal` and `reason` for a refused one, `reason` for an error.
    pub fn to_json(&self) -> serde_json::Value {
        let mut value = serde_json::json!({
            "file": self.path.display().to_string(),
            "result": self.outcome.label().to_ascii_lowercase(),
        });
        let fields = match &self.outcome {
            Outcome::Ok(report) | Outcome::Mismatch(report) | Outcome::Updated(report) => {
                serde_json::json!({
                    "session_id": report.session_id,
                    "calls": report.calls,
                    "responses": report.responses,
                    "differences": report.mismatches.iter().map(difference_json).collect::<Vec<_>>(),
                })
            }
            Outcome::Refused(refusal) => serde_json::json!({
                "refusal": refusal.kind(),
                "reason": refusal.to_string(),
            }),
            Outcome::Error(e) => serde_json::json!({ "reason": e.to_string() }),
        };
        if let (Some(value), serde_json::Value::Object(fields)) = (value.as_object_mut(), fields) {
            value.extend(fields);
        }
        value
    }
}

fn difference_json(m: &Mismatch) -> serde_json::Value {
    serde_json::json!({
        "call": m.call,
        "rpc": m.rpc,
        "message": m.message_index.to_string(),
        "path": m.difference.path,
        "expected": m.difference.expected,
        "actual": m.difference.actual,
    })
}

/// How many files ended each way.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    /// Replayed OK.
    pub ok: usize,
    /// Differed.
    pub mismatch: usize,
    /// Rewritten.
    pub updated: usize,
    /// Refused.
    pub refused: usize,
    /// Could not be replayed.
    pub error: usize,
}

impl Tally {
    /// The counts of `results`.
    pub fn of(results: &[FileResult]) -> Self {
        let mut tally = Self::default();
        for r in results {
            let count = match r.outcome {
                Outcome::Ok(_) => &mut tally.ok,
                Outcome::Mismatch(_) => &mut tally.mismatch,
                Outcome::Updated(_) => &mut tally.updated,
                Outcome::Refused(_) => &mut tally.refused,
                Outcome::Error(_) => &mut tally.error,
            };
            *count += 1;
        }
        tally
    }

    /// Files counted.
    pub fn files(&self) -> usize {
        self.ok + self.mismatch + self.updated + self.refused + self.error
    }

    /// Whether every file replayed OK (or was updated): a refused file is not verified either.
    pub fn all_ok(&self) -> bool {
        self.mismatch + self.refused + self.error == 0
    }

    /// `10 files: 7 OK, 1 MISMATCH, 1 REFUSED, 1 ERROR` (UPDATED only when there are some).
    pub fn line(&self) -> String {
        let updated = if self.updated > 0 {
            format!(", {} UPDATED", self.updated)
        } else {
            String::new()
        };
        format!(
            "{} files: {} OK, {} MISMATCH, {} REFUSED, {} ERROR{updated}",
            self.files(),
            self.ok,
            self.mismatch,
            self.refused,
            self.error
        )
    }

    /// The counts as a JSON object.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "files": self.files(),
            "ok": self.ok,
            "mismatch": self.mismatch,
            "updated": self.updated,
            "refused": self.refused,
            "error": self.error,
        })
    }
}

/// The `--json` document: `{"files": [FileResult::to_json...], "summary": Tally::to_json}`.
pub fn json_document(results: &[FileResult]) -> serde_json::Value {
    serde_json::json!({
        "files": results.iter().map(FileResult::to_json).collect::<Vec<_>>(),
        "summary": Tally::of(results).to_json(),
    })
}

/// What to run: a recording, or a directory that held none (reported as an error).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    /// A recording file.
    File(PathBuf),
    /// A directory without any `*.mcap`, or one that could not be listed.
    Empty {
        /// The directory.
        dir: PathBuf,
        /// Why it gave nothing.
        reason: String,
    },
}

/// The recordings `paths` stand for: a file as given, a directory as its `*.mcap` files
/// (recursively, sorted by path).
pub fn expand(paths: &[PathBuf]) -> Vec<Input> {
    let mut inputs = Vec::new();
    for path in paths {
        if !path.is_dir() {
            inputs.push(Input::File(path.clone()));
            continue;
        }
        let mut found = Vec::new();
        match collect_mcap(path, &mut found) {
            Err(e) => inputs.push(Input::Empty {
                dir: path.clone(),
                reason: e.to_string(),
            }),
            Ok(()) if found.is_empty() => inputs.push(Input::Empty {
                dir: path.clone(),
                reason: "no .mcap recording under this directory".to_owned(),
            }),
            Ok(()) => {
                found.sort();
                inputs.extend(found.into_iter().map(Input::File));
            }
        }
    }
    inputs
}

fn collect_mcap(dir: &Path, found: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let path = entry.path();
        // file_type does not follow links: a linked directory is skipped, a linked file kept.
        if entry.file_type()?.is_dir() {
            collect_mcap(&path, found)?;
        } else if path.extension().is_some_and(|e| e == "mcap") && path.is_file() {
            found.push(path);
        }
    }
    Ok(())
}

/// Runs `action` on every input with at most `jobs` at once (at least one), calling `report`
/// with each result in input order as soon as it and those before it are done; returns them
/// all.
pub fn run(
    inputs: &[Input],
    jobs: usize,
    action: Action,
    mut report: impl FnMut(&FileResult),
) -> Vec<FileResult> {
    let workers = jobs.clamp(1, inputs.len().max(1));
    let next = AtomicUsize::new(0);
    let (send, receive) = mpsc::channel::<(usize, FileResult)>();
    let mut done: Vec<Option<FileResult>> = inputs.iter().map(|_| None).collect();
    std::thread::scope(|scope| {
        for _ in 0..workers {
            // Each worker owns a sender: when they have all ended (a panic included), the
            // receiving loop below ends instead of waiting forever.
            let (next, send) = (&next, send.clone());
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(input) = inputs.get(i) else {
                        return;
                    };
                    let result = run_one(input, action);
                    if send.send((i, result)).is_err() {
                        return;
                    }
                }
            });
        }
        drop(send);
        let mut printed = 0;
        while let Ok((i, result)) = receive.recv() {
            done[i] = Some(result);
            while let Some(Some(result)) = done.get(printed) {
                report(result);
                printed += 1;
            }
        }
    });
    done.into_iter().flatten().collect()
}

fn run_one(input: &Input, action: Action) -> FileResult {
    match input {
        Input::Empty { dir, reason } => FileResult {
            path: dir.clone(),
            outcome: Outcome::Error(ReplayError::Io {
                path: dir.clone(),
                source: std::io::Error::other(reason.clone()),
            }),
        },
        Input::File(path) => {
            let result = match action {
                Action::Replay(mode) => super::replay_file_in(path, mode),
                Action::Update => super::update_file(path),
            };
            FileResult {
                path: path.clone(),
                outcome: Outcome::of(action, result),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_expands_to_its_recordings_in_path_order() {
        let dir = std::env::temp_dir().join(format!("holoplan-batch-{}", std::process::id()));
        let sub = dir.join("b");
        std::fs::create_dir_all(&sub).unwrap();
        for f in ["z.mcap", "a.mcap", "notes.txt"] {
            std::fs::write(dir.join(f), b"").unwrap();
        }
        std::fs::write(sub.join("m.mcap"), b"").unwrap();
        let empty = dir.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let inputs = expand(&[dir.clone(), PathBuf::from("given.mcap"), empty.clone()]);
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(
            inputs[..4],
            [
                Input::File(dir.join("a.mcap")),
                Input::File(sub.join("m.mcap")),
                Input::File(dir.join("z.mcap")),
                Input::File(PathBuf::from("given.mcap")),
            ]
        );
        assert!(matches!(&inputs[4], Input::Empty { dir, .. } if *dir == empty));
        assert_eq!(inputs.len(), 5);
    }

    #[test]
    fn results_come_back_in_input_order_whatever_the_job_count() {
        let inputs: Vec<Input> = (0..7)
            .map(|i| Input::File(PathBuf::from(format!("/nonexistent/holoplan/{i}.mcap"))))
            .collect();
        for jobs in [0, 1, 3, 64] {
            let mut reported = Vec::new();
            let results = run(
                &inputs,
                jobs,
                Action::Replay(ReplayMode::FirstDifference),
                |r| {
                    reported.push(r.path.clone());
                },
            );
            let paths: Vec<PathBuf> = results.iter().map(|r| r.path.clone()).collect();
            let expected: Vec<PathBuf> = inputs
                .iter()
                .map(|i| match i {
                    Input::File(p) => p.clone(),
                    Input::Empty { dir, .. } => dir.clone(),
                })
                .collect();
            assert_eq!(paths, expected, "jobs {jobs}");
            assert_eq!(reported, expected, "jobs {jobs}");
            let tally = Tally::of(&results);
            assert_eq!(tally.error, 7);
            assert!(!tally.all_ok());
        }
    }
}
