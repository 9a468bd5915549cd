//! `compare_calls`: replay's check of one call's live responses and status against the
//! recording. Responses are compared pairwise in order, then the status, then the count, so the
//! first reported difference is the earliest one a client would have seen.

use crate::contract::RpcStatusRecord;
use crate::diff::{FieldDifference, first_difference};
use crate::reader::RecordedCall;
use prost_reflect::DescriptorPool;
use std::fmt;

/// Which part of a call differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageIndex {
    /// The i-th response (0-based).
    Response(usize),
    /// The final status.
    Status,
    /// The number of responses.
    ResponseCount,
}

impl fmt::Display for MessageIndex {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Response(i) => write!(f, "response[{i}]"),
            Self::Status => f.write_str("status"),
            Self::ResponseCount => f.write_str("responses"),
        }
    }
}

/// A replayed call that did not reproduce its recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    /// Call number.
    pub call: u32,
    /// Method name.
    pub rpc: String,
    /// Which message differs.
    pub message_index: MessageIndex,
    /// The first difference in it.
    pub difference: FieldDifference,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "MISMATCH call {} {} {}: {}",
            self.call, self.rpc, self.message_index, self.difference
        )
    }
}

impl std::error::Error for Mismatch {}

/// Compares a replayed call (`actual_responses` encoded in order, `actual_status`) with its
/// recording. A recording that ends before the call's status (a crash) compares responses only.
pub fn compare_calls(
    pool: &DescriptorPool,
    expected: &RecordedCall,
    actual_responses: &[Vec<u8>],
    actual_status: &RpcStatusRecord,
) -> Result<(), Mismatch> {
    let mismatch = |message_index, difference| Mismatch {
        call: expected.call,
        rpc: expected.rpc.clone(),
        message_index,
        difference,
    };
    for (i, (e, a)) in expected.responses.iter().zip(actual_responses).enumerate() {
        if let Some(d) = first_difference(pool, &e.message_type, &e.data, a) {
            return Err(mismatch(MessageIndex::Response(i), d));
        }
    }
    if let Some(status) = &expected.status
        && let Some(d) = status_difference(status, actual_status)
    {
        return Err(mismatch(MessageIndex::Status, d));
    }
    let (e, a) = (expected.responses.len(), actual_responses.len());
    let complete = expected.status.is_some();
    if e != a && (complete || a < e) {
        return Err(mismatch(
            MessageIndex::ResponseCount,
            FieldDifference {
                path: "count".to_owned(),
                expected: e.to_string(),
                actual: a.to_string(),
            },
        ));
    }
    Ok(())
}

fn status_difference(e: &RpcStatusRecord, a: &RpcStatusRecord) -> Option<FieldDifference> {
    let diff = |path: &str, expected: String, actual: String| {
        Some(FieldDifference {
            path: path.to_owned(),
            expected,
            actual,
        })
    };
    if e.code != a.code {
        // The message says why the code changed (which field a replayed request failed on).
        let with_message = |code: i32, message: &str| {
            if message.is_empty() {
                code.to_string()
            } else {
                format!("{code} ({message:?})")
            }
        };
        return diff(
            "code",
            with_message(e.code, &e.message),
            with_message(a.code, &a.message),
        );
    }
    if e.message != a.message {
        return diff(
            "message",
            format!("{:?}", e.message),
            format!("{:?}", a.message),
        );
    }
    if e.details != a.details {
        return diff(
            "details",
            format!("{} bytes", e.details.len()),
            format!("{} bytes", a.details.len()),
        );
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_api::{DESCRIPTOR_SET, plan_response, scripted_bytes};
    use crate::{WriterOptions, read_session};
    use prost::Message;

    fn recorded() -> (DescriptorPool, Vec<RecordedCall>) {
        let rec = read_session(&scripted_bytes(WriterOptions::default())).unwrap();
        (DescriptorPool::decode(DESCRIPTOR_SET).unwrap(), rec.calls)
    }

    fn replayed(call: &RecordedCall) -> (Vec<Vec<u8>>, RpcStatusRecord) {
        (
            call.responses.iter().map(|r| r.data.clone()).collect(),
            call.status.clone().unwrap_or_default(),
        )
    }

    #[test]
    fn identical_calls_match() {
        let (pool, calls) = recorded();
        for call in &calls {
            let (responses, status) = replayed(call);
            assert_eq!(compare_calls(&pool, call, &responses, &status), Ok(()));
        }
    }

    #[test]
    fn prints_the_first_difference() {
        let (pool, mut calls) = recorded();
        let mut expected = plan_response();
        expected.candidates[2].length_m = 1.2345;
        let plan = &mut calls[1];
        plan.call = 7;
        plan.responses[0].data = expected.encode_to_vec();
        let mut actual = expected.clone();
        actual.candidates[2].length_m = 1.2346;
        let m = compare_calls(
            &pool,
            plan,
            &[actual.encode_to_vec()],
            &RpcStatusRecord::ok(),
        )
        .unwrap_err();
        assert_eq!(m.message_index, MessageIndex::Response(0));
        assert_eq!(
            m.to_string(),
            "MISMATCH call 7 PlanCandidates response[0]: candidates[2].length_m: expected 1.2345 got 1.2346"
        );
    }

    #[test]
    fn compares_status_then_count() {
        let (pool, calls) = recorded();
        let failed = &calls[2]; // SelectPath NOT_FOUND
        let m = compare_calls(&pool, failed, &[], &RpcStatusRecord::ok()).unwrap_err();
        assert_eq!(
            m.to_string(),
            "MISMATCH call 2 SelectPath status: code: expected 5 (\"plan 9 not found\") got 0"
        );
        let other_message = RpcStatusRecord {
            code: 5,
            message: "plan 8 not found".into(),
            details: vec![],
        };
        let m = compare_calls(&pool, failed, &[], &other_message).unwrap_err();
        assert_eq!(
            m.to_string(),
            "MISMATCH call 2 SelectPath status: message: expected \"plan 9 not found\" got \"plan 8 not found\""
        );
        let execute = &calls[4];
        let (mut responses, status) = replayed(execute);
        responses.pop();
        let m = compare_calls(&pool, execute, &responses, &status).unwrap_err();
        assert_eq!(
            m.to_string(),
            "MISMATCH call 4 Execute responses: count: expected 3 got 2"
        );
        // A stream that broke: the status difference is the one reported.
        let broken = RpcStatusRecord {
            code: 10,
            ..RpcStatusRecord::ok()
        };
        let m = compare_calls(&pool, execute, &responses, &broken).unwrap_err();
        assert_eq!(m.message_index, MessageIndex::Status);
    }

    #[test]
    fn a_call_cut_by_a_crash_compares_what_was_recorded() {
        let (pool, mut calls) = recorded();
        let execute = &mut calls[4];
        let (responses, status) = replayed(execute);
        execute.responses.truncate(1);
        execute.status = None;
        assert_eq!(compare_calls(&pool, execute, &responses, &status), Ok(()));
        assert!(compare_calls(&pool, execute, &[], &status).is_err());
    }
}
