//! `summarize`: what `holoplan inspect` prints about a recording: the session, each RPC with its
//! counts and timings (from the timing channel), the plans' candidate counts, the selections and
//! the outcome. Candidate and selection details come from a dynamic decode of well-known field
//! names (`candidates`, `status`); when a recording lacks them the summary simply says less.

use crate::diff::render_message_brief;
use crate::reader::{RecordedCall, Recording};
use prost_reflect::{DynamicMessage, Kind, ReflectMessage, Value};
use std::collections::BTreeMap;
use std::fmt;

/// Counts and timings of one RPC.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RpcStats {
    /// Recorded calls.
    pub calls: u64,
    /// Calls that ended OK.
    pub ok: u64,
    /// Calls that ended with an error status.
    pub failed: u64,
    /// Calls without a status (the recording ended first).
    pub unfinished: u64,
    /// Responses over all calls.
    pub responses: u64,
    /// Calls with a timing record.
    pub timed: u64,
    /// Sum of the timed durations, ns.
    pub total_duration_ns: u64,
    /// Longest timed duration, ns.
    pub max_duration_ns: u64,
}

/// One PlanCandidates response.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlanSummary {
    /// Call number.
    pub call: u32,
    /// Number of candidates.
    pub candidates: usize,
    /// Candidates by their `status` enum value name, when candidates have one.
    pub by_status: BTreeMap<String, usize>,
}

/// What `holoplan inspect` shows.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Summary {
    /// Session id from the metadata.
    pub session_id: Option<String>,
    /// Session seed from the metadata.
    pub session_seed: Option<u64>,
    /// Server version from the metadata.
    pub server_version: Option<String>,
    /// The writer's library string.
    pub library: String,
    /// Whether the file was whole.
    pub complete: bool,
    /// Records lost while recording.
    pub dropped_records: u64,
    /// Per method.
    pub rpcs: BTreeMap<String, RpcStats>,
    /// Each plan's candidates.
    pub plans: Vec<PlanSummary>,
    /// Each SelectPath request, rendered (call, text).
    pub selections: Vec<(u32, String)>,
    /// The last Execute call: its status and last progress message, rendered.
    pub outcome: Option<String>,
    /// Robot feedback messages.
    pub robot_feedback: usize,
    /// Message counts of the other topics.
    pub other_topics: BTreeMap<String, u64>,
}

/// Summarizes a recording.
pub fn summarize(recording: &Recording) -> Summary {
    let mut summary = Summary {
        session_id: recording.metadata.as_ref().map(|m| m.session_id.clone()),
        session_seed: recording.metadata.as_ref().map(|m| m.session_seed),
        server_version: recording
            .metadata
            .as_ref()
            .map(|m| m.server_version.clone()),
        library: recording.library.clone(),
        complete: recording.complete,
        dropped_records: recording.dropped_records(),
        robot_feedback: recording.robot_feedback.len(),
        other_topics: recording.other_topics.clone(),
        ..Summary::default()
    };
    for call in &recording.calls {
        let stats = summary.rpcs.entry(call.rpc.clone()).or_default();
        stats.calls += 1;
        stats.responses += call.responses.len() as u64;
        match &call.status {
            Some(s) if s.code == 0 => stats.ok += 1,
            Some(_) => stats.failed += 1,
            None => stats.unfinished += 1,
        }
        match call.rpc.as_str() {
            "PlanCandidates" => summary.plans.extend(plan_summary(recording, call)),
            "SelectPath" => {
                if let Some(m) = decode(recording, &call.request.message_type, &call.request.data) {
                    summary
                        .selections
                        .push((call.call, render_message_brief(&m)));
                }
            }
            // A selection by hologram motion: the response's `selection`, once it is set.
            "ReportHologramMotion" => {
                let selected = call
                    .responses
                    .iter()
                    .rev()
                    .filter_map(|r| decode(recording, &r.message_type, &r.data))
                    .find_map(|m| {
                        let field = m.descriptor().get_field_by_name("selection")?;
                        m.has_field(&field).then(|| match &*m.get_field(&field) {
                            Value::Message(selection) => render_message_brief(selection),
                            other => format!("{other:?}"),
                        })
                    });
                if let Some(text) = selected {
                    summary.selections.push((call.call, text));
                }
            }
            _ => {}
        }
    }
    for timing in &recording.timings {
        let stats = summary.rpcs.entry(timing.rpc.clone()).or_default();
        stats.timed += 1;
        stats.total_duration_ns = stats.total_duration_ns.saturating_add(timing.duration_ns);
        stats.max_duration_ns = stats.max_duration_ns.max(timing.duration_ns);
    }
    summary.outcome = recording
        .calls
        .iter()
        .rev()
        .find(|c| c.rpc == "Execute")
        .map(|c| outcome(recording, c));
    summary
}

/// Decodes with the message's own schema record (each carries only its type's files).
fn decode(recording: &Recording, message_type: &str, data: &[u8]) -> Option<DynamicMessage> {
    let pool = recording.pool_for(message_type).ok()?;
    DynamicMessage::decode(pool.get_message_by_name(message_type)?, data).ok()
}

fn plan_summary(recording: &Recording, call: &RecordedCall) -> Vec<PlanSummary> {
    call.responses
        .iter()
        .filter_map(|r| decode(recording, &r.message_type, &r.data))
        .filter_map(|m| {
            let field = m.descriptor().get_field_by_name("candidates")?;
            let value = m.get_field(&field);
            let Value::List(candidates) = &*value else {
                return None;
            };
            let mut by_status = BTreeMap::new();
            for candidate in candidates {
                let Value::Message(c) = candidate else {
                    continue;
                };
                let Some(status_field) = c.descriptor().get_field_by_name("status") else {
                    continue;
                };
                let Kind::Enum(kind) = status_field.kind() else {
                    continue;
                };
                let number = c.get_field(&status_field).as_enum_number().unwrap_or(0);
                let name = kind
                    .get_value(number)
                    .map_or_else(|| number.to_string(), |v| v.name().to_owned());
                *by_status.entry(name).or_insert(0) += 1;
            }
            Some(PlanSummary {
                call: call.call,
                candidates: candidates.len(),
                by_status,
            })
        })
        .collect()
}

fn outcome(recording: &Recording, call: &RecordedCall) -> String {
    let status = match &call.status {
        Some(s) if s.code == 0 => "OK".to_owned(),
        Some(s) => format!("code {} {:?}", s.code, s.message),
        None => "unfinished (recording ended)".to_owned(),
    };
    let last = call
        .responses
        .last()
        .and_then(|r| decode(recording, &r.message_type, &r.data))
        .map(|m| format!(", last {}", render_message_brief(&m)))
        .unwrap_or_default();
    format!(
        "call {} Execute: {status}, {} responses{last}",
        call.call,
        call.responses.len()
    )
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let or_unknown = |v: &Option<String>| v.clone().unwrap_or_else(|| "?".to_owned());
        writeln!(
            f,
            "session {} seed {} server {} ({})",
            or_unknown(&self.session_id),
            self.session_seed
                .map_or_else(|| "?".to_owned(), |s| s.to_string()),
            or_unknown(&self.server_version),
            self.library
        )?;
        if !self.complete {
            writeln!(f, "INCOMPLETE: the file ends without its summary (crash?)")?;
        }
        if self.dropped_records > 0 {
            writeln!(
                f,
                "LOST {} records while recording: not replayable",
                self.dropped_records
            )?;
        }
        writeln!(f, "rpcs:")?;
        for (rpc, s) in &self.rpcs {
            write!(
                f,
                "  {rpc}: {} calls ({} ok, {} failed, {} unfinished), {} responses",
                s.calls, s.ok, s.failed, s.unfinished, s.responses
            )?;
            if s.timed > 0 {
                write!(
                    f,
                    ", mean {:.3} ms, max {:.3} ms",
                    ms(s.total_duration_ns) / s.timed as f64,
                    ms(s.max_duration_ns)
                )?;
            }
            writeln!(f)?;
        }
        for plan in &self.plans {
            write!(
                f,
                "plan (call {}): {} candidates",
                plan.call, plan.candidates
            )?;
            for (status, n) in &plan.by_status {
                write!(f, ", {status} {n}")?;
            }
            writeln!(f)?;
        }
        for (call, selection) in &self.selections {
            writeln!(f, "selection (call {call}): {selection}")?;
        }
        if let Some(outcome) = &self.outcome {
            writeln!(f, "outcome: {outcome}")?;
        }
        writeln!(f, "robot feedback: {} messages", self.robot_feedback)?;
        for (topic, n) in &self.other_topics {
            writeln!(f, "{topic}: {n} messages")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_api::scripted_bytes;
    use crate::{WriterOptions, read_session};

    #[test]
    fn summarizes_the_scripted_session() {
        let rec = read_session(&scripted_bytes(WriterOptions::default())).unwrap();
        let s = summarize(&rec);
        assert_eq!(s.session_id.as_deref(), Some("test-session"));
        assert_eq!(s.session_seed, Some(42));
        assert!(s.complete);
        let select = &s.rpcs["SelectPath"];
        assert_eq!(
            (select.calls, select.ok, select.failed, select.unfinished),
            (2, 1, 1, 0)
        );
        assert_eq!(select.timed, 2);
        assert_eq!(select.total_duration_ns, 100_002 + 100_003);
        assert_eq!(select.max_duration_ns, 100_003);
        assert_eq!(s.rpcs["Execute"].responses, 3);
        assert_eq!(s.plans.len(), 1);
        assert_eq!(s.plans[0].candidates, 3);
        assert_eq!(s.plans[0].by_status.get("CANDIDATE_STATUS_FOUND"), Some(&2));
        assert_eq!(
            s.plans[0].by_status.get("CANDIDATE_STATUS_NO_PATH"),
            Some(&1)
        );
        assert_eq!(
            s.selections,
            vec![
                (
                    2,
                    "SelectPathRequest { plan_id: 9, candidate_id: 1 }".to_owned()
                ),
                (
                    3,
                    "SelectPathRequest { plan_id: 1, candidate_id: 1 }".to_owned()
                ),
            ]
        );
        let outcome = s.outcome.clone().unwrap();
        assert_eq!(
            outcome,
            "call 4 Execute: OK, 3 responses, last ExecuteProgress { fraction: 1.0, state: \"done\" }"
        );
        let text = s.to_string();
        assert!(
            text.contains("session test-session seed 42 server 0.1.0-test"),
            "{text}"
        );
        assert!(
            text.contains(
                "SelectPath: 2 calls (1 ok, 1 failed, 0 unfinished), 1 responses, mean 0.100 ms"
            ),
            "{text}"
        );
        assert!(
            text.contains(
                "plan (call 1): 3 candidates, CANDIDATE_STATUS_FOUND 2, CANDIDATE_STATUS_NO_PATH 1"
            ),
            "{text}"
        );
        assert!(text.contains("robot feedback: 6 messages"), "{text}");
        assert!(text.contains("/foxglove/scene: 1 messages"), "{text}");
        assert!(!text.contains("INCOMPLETE"), "{text}");
    }
}
