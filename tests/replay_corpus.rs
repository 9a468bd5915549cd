//! `holoplan replay` over a corpus as a user runs it: a directory of recordings (replayed in
//! parallel) with files that replay OK, one whose answers differ and ones this build refuses (a
//! future recorder format, another robot model); `--json`; and `--diff`, which reports every
//! differing call instead of the first.

#[path = "support/mcap_rewrite.rs"]
mod mcap_rewrite;

use std::{
    path::{Path, PathBuf},
    process::{Command, Output},
};

use holoplan_proto::pb;
use holoplan_server::replay::{self, golden::Script};
use mcap_rewrite::{PLAIN, rewrite, rewrite_with_metadata};
use prost::Message;

fn holoplan(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_holoplan"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The calibrate golden session with one metadata key replaced.
fn with_metadata(original: &[u8], key: &str, value: &str) -> Vec<u8> {
    rewrite_with_metadata(
        original,
        &PLAIN,
        |record| {
            if record.name == "holoplan" {
                assert!(record.metadata.contains_key(key), "{key}");
                record.metadata.insert(key.to_owned(), value.to_owned());
            }
        },
        |_, _, data| data.to_vec(),
    )
}

/// The calibrate golden session with its Calibrate, ReportAccuracy and GetSession answers
/// altered (one field each); returns the bytes and the altered (call, rpc, path)s in call order.
fn three_answers_altered(original: &[u8]) -> (Vec<u8>, Vec<(u32, &'static str, &'static str)>) {
    let mut altered = Vec::new();
    let bytes = rewrite(original, &PLAIN, |topic, call, data| {
        let rpc = topic
            .strip_prefix("/holoplan.v1.HoloPlan/")
            .and_then(|t| t.strip_suffix("/response"));
        match rpc {
            Some("Calibrate") => {
                let mut r = pb::CalibrateResponse::decode(data).unwrap();
                r.seed ^= 1;
                altered.push((call, "Calibrate", "seed"));
                r.encode_to_vec()
            }
            Some("ReportAccuracy") => {
                let mut r = pb::ReportAccuracyResponse::decode(data).unwrap();
                r.x.as_mut().unwrap().mean_m += 1e-9;
                altered.push((call, "ReportAccuracy", "x.mean_m"));
                r.encode_to_vec()
            }
            Some("GetSession") => {
                let mut r = pb::GetSessionResponse::decode(data).unwrap();
                r.session.as_mut().unwrap().label.push('!');
                altered.push((call, "GetSession", "session.label"));
                r.encode_to_vec()
            }
            _ => data.to_vec(),
        }
    });
    altered.sort();
    assert_eq!(altered.len(), 3, "{altered:?}");
    (bytes, altered)
}

struct Corpus {
    dir: tempfile::TempDir,
    ok: [PathBuf; 2],
    mismatch: PathBuf,
    refused_format: PathBuf,
    refused_model: PathBuf,
}

/// A corpus directory: two OK files (one in a subdirectory), one whose answers differ, two that
/// this build refuses, and a file that is not a recording (ignored).
fn corpus() -> Corpus {
    let dir = tempfile::tempdir().unwrap();
    let calibrate = replay::golden::record_blocking(Script::Calibrate).unwrap();
    let invalid = replay::golden::record_blocking(Script::InvalidRequest).unwrap();
    let sub = dir.path().join("older");
    std::fs::create_dir(&sub).unwrap();
    let write = |path: PathBuf, bytes: &[u8]| {
        std::fs::write(&path, bytes).unwrap();
        path
    };
    let ok = [
        write(dir.path().join("calibrate.mcap"), &calibrate),
        write(sub.join("invalid_request.mcap"), &invalid),
    ];
    let mismatch = write(
        dir.path().join("altered.mcap"),
        &three_answers_altered(&calibrate).0,
    );
    let refused_format = write(
        sub.join("future_format.mcap"),
        &with_metadata(&calibrate, "format_version", "99"),
    );
    let refused_model = write(
        dir.path().join("other_model.mcap"),
        &with_metadata(&calibrate, "robot_model_digest", &"ab".repeat(32)),
    );
    std::fs::write(dir.path().join("notes.txt"), "not a recording").unwrap();
    Corpus {
        dir,
        ok,
        mismatch,
        refused_format,
        refused_model,
    }
}

fn line_for<'a>(text: &'a str, path: &Path) -> &'a str {
    let shown = format!(" {}:", path.display());
    let lines: Vec<&str> = text.lines().filter(|l| l.contains(&shown)).collect();
    assert_eq!(lines.len(), 1, "one line for {shown}:\n{text}");
    lines[0]
}

#[test]
fn a_directory_replays_every_recording_and_fails_on_any_mismatch() {
    let c = corpus();
    let out = holoplan(&[
        "replay".as_ref(),
        "--jobs".as_ref(),
        "3".as_ref(),
        c.dir.path().as_os_str(),
    ]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    for ok in &c.ok {
        assert!(line_for(&text, ok).starts_with("OK "), "{text}");
    }
    let mismatch = line_for(&text, &c.mismatch);
    assert!(
        mismatch.starts_with("MISMATCH ") && mismatch.contains("Calibrate response[0]: seed:"),
        "{text}"
    );
    let format = line_for(&text, &c.refused_format);
    assert!(
        format.starts_with("REFUSED ") && format.contains("recorder format version 99"),
        "{text}"
    );
    let model = line_for(&text, &c.refused_model);
    assert!(
        model.starts_with("REFUSED ") && model.contains("robot model digest"),
        "{text}"
    );
    assert!(!text.contains("notes.txt"), "{text}");
    // Files in path order, then the summary.
    let files: Vec<&str> = text.lines().collect();
    assert_eq!(files.len(), 6, "{text}");
    let mut sorted = files[..5].to_vec();
    sorted.sort_by_key(|l| l.split_once(' ').map(|(_, rest)| rest.to_owned()));
    assert_eq!(sorted, files[..5], "{text}");
    assert_eq!(files[5], "5 files: 2 OK, 1 MISMATCH, 2 REFUSED, 0 ERROR");

    // The same corpus without the bad files passes.
    let out = holoplan(&["replay".as_ref(), c.ok[0].as_os_str(), c.ok[1].as_os_str()]);
    assert!(out.status.success(), "{}", stdout(&out));
    assert!(stdout(&out).ends_with("2 files: 2 OK, 0 MISMATCH, 0 REFUSED, 0 ERROR\n"));
}

#[test]
fn refusals_are_not_mismatches_and_exit_1() {
    let c = corpus();
    for (file, kind) in [
        (&c.refused_format, "format_version"),
        (&c.refused_model, "robot_model"),
    ] {
        let out = holoplan(&["replay".as_ref(), "--json".as_ref(), file.as_os_str()]);
        assert_eq!(out.status.code(), Some(1), "{}", stdout(&out));
        let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let result = &json["files"][0];
        assert_eq!(result["result"], "refused", "{json}");
        assert_eq!(result["refusal"], kind, "{json}");
        assert!(result.get("differences").is_none(), "{json}");
        assert_eq!(json["summary"]["refused"], 1, "{json}");
        assert_eq!(json["summary"]["mismatch"], 0, "{json}");
    }
    // In the library too: the refusal is its own error, with both digests.
    let bytes = std::fs::read(&c.refused_model).unwrap();
    match replay::replay_bytes(&bytes) {
        Err(replay::ReplayError::Refused(replay::Refusal::RobotModel {
            recorded,
            this_build,
        })) => {
            assert_eq!(recorded, "ab".repeat(32));
            assert_eq!(this_build.len(), 64);
            assert_ne!(recorded, this_build);
        }
        other => panic!("expected a robot model refusal, got {other:?}"),
    }
    let bytes = std::fs::read(&c.refused_format).unwrap();
    assert!(matches!(
        replay::replay_bytes(&bytes),
        Err(replay::ReplayError::Refused(
            replay::Refusal::FormatVersion { recorded: 99 }
        ))
    ));
}

#[test]
fn json_results_have_one_entry_per_file_and_a_summary() {
    let c = corpus();
    let out = holoplan(&[
        "replay".as_ref(),
        "--json".as_ref(),
        "--jobs".as_ref(),
        "2".as_ref(),
        c.dir.path().as_os_str(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", stdout(&out)));
    let files = json["files"].as_array().unwrap();
    assert_eq!(files.len(), 5, "{json}");
    let by_file = |path: &Path| {
        files
            .iter()
            .find(|f| f["file"] == path.display().to_string())
            .unwrap_or_else(|| panic!("{} missing: {json}", path.display()))
    };
    for ok in &c.ok {
        let f = by_file(ok);
        assert_eq!(f["result"], "ok", "{f}");
        assert_eq!(f["calls"], 5, "{f}");
        assert_eq!(f["differences"], serde_json::json!([]), "{f}");
    }
    let m = by_file(&c.mismatch);
    assert_eq!(m["result"], "mismatch", "{m}");
    let differences = m["differences"].as_array().unwrap();
    // Without --diff, the first difference only.
    assert_eq!(differences.len(), 1, "{m}");
    assert_eq!(differences[0]["rpc"], "Calibrate", "{m}");
    assert_eq!(differences[0]["message"], "response[0]", "{m}");
    assert_eq!(differences[0]["path"], "seed", "{m}");
    assert_ne!(differences[0]["expected"], differences[0]["actual"], "{m}");
    assert_eq!(by_file(&c.refused_format)["result"], "refused");
    assert_eq!(by_file(&c.refused_model)["result"], "refused");
    assert_eq!(
        json["summary"],
        serde_json::json!({
            "files": 5, "ok": 2, "mismatch": 1, "updated": 0, "refused": 2, "error": 0
        })
    );
}

#[test]
fn diff_reports_every_differing_call_with_its_first_difference() {
    let dir = tempfile::tempdir().unwrap();
    let original = replay::golden::record_blocking(Script::Calibrate).unwrap();
    let (bytes, altered) = three_answers_altered(&original);
    let file = dir.path().join("altered.mcap");
    std::fs::write(&file, &bytes).unwrap();

    // Without --diff: the first difference ends the replay.
    let out = holoplan(&["replay".as_ref(), file.as_os_str()]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    let (call, rpc, path) = altered[0];
    let lines: Vec<&str> = text.lines().collect();
    let prefix = format!(
        "MISMATCH {}: call {call} {rpc} response[0]: {path}: expected ",
        file.display()
    );
    assert_eq!(lines.len(), 1, "{text}");
    assert!(lines[0].starts_with(&prefix), "{text}");

    // With --diff: every altered call, in call order, each with the field altered in it.
    let out = holoplan(&["replay".as_ref(), "--diff".as_ref(), file.as_os_str()]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        format!("MISMATCH {}: 3 differing calls of 5", file.display()),
        "{text}"
    );
    assert_eq!(lines.len(), 4, "{text}");
    for (line, (call, rpc, path)) in lines[1..].iter().zip(&altered) {
        let prefix = format!("  call {call} {rpc} response[0]: {path}: expected ");
        assert!(
            line.starts_with(&prefix),
            "{line:?} should start {prefix:?}"
        );
    }

    let out = holoplan(&[
        "replay".as_ref(),
        "--diff".as_ref(),
        "--json".as_ref(),
        file.as_os_str(),
    ]);
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let differences = json["files"][0]["differences"].as_array().unwrap();
    let got: Vec<(u64, &str, &str)> = differences
        .iter()
        .map(|d| {
            (
                d["call"].as_u64().unwrap(),
                d["rpc"].as_str().unwrap(),
                d["path"].as_str().unwrap(),
            )
        })
        .collect();
    let want: Vec<(u64, &str, &str)> = altered
        .iter()
        .map(|&(c, r, p)| (u64::from(c), r, p))
        .collect();
    assert_eq!(got, want, "{json}");

    // An unaltered recording under --diff is OK.
    let ok = dir.path().join("calibrate.mcap");
    std::fs::write(&ok, &original).unwrap();
    let out = holoplan(&["replay".as_ref(), "--diff".as_ref(), ok.as_os_str()]);
    assert!(out.status.success(), "{}", stdout(&out));
}

/// The compatibility policy (recordings/README.md): version 2 is version 3 without executions'
/// recorded decisions, so a version-2 file replays as recorded; version 1 is refused.
#[test]
fn format_version_2_replays_and_1_is_refused() {
    let stopped = replay::golden::record_blocking(Script::StoppedExecution).unwrap();
    let v2 = replay::replay_bytes(&with_metadata(&stopped, "format_version", "2")).unwrap();
    assert!(v2.is_ok(), "{v2}");
    let v1 = replay::replay_bytes(&with_metadata(&stopped, "format_version", "1")).unwrap_err();
    assert!(
        matches!(v1, replay::ReplayError::Refused(_)),
        "version 1: {v1}"
    );
}
