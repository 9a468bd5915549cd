//! `first_difference`: where two encodings of one message type first differ, as a proto field
//! path (`candidates[2].waypoints[17].position.x`) with both values.
//!
//! Equal bytes are equal (fast path). Otherwise both sides are decoded with prost-reflect and
//! walked in field-number order: repeated fields by index (then length), nested messages
//! recursively, maps in key order, unknown fields compared as bytes. Floats print with full
//! precision (Rust's shortest round-trip form) and with their bits when the texts look equal.
//! Bytes that differ but decode equal (another field order, packed vs unpacked) still report a
//! difference, at the path `(encoding)`, so differing bytes never compare equal.

use prost_reflect::{
    DescriptorPool, DynamicMessage, FieldDescriptor, Kind, MapKey, MessageDescriptor,
    ReflectMessage, Value,
};
use std::borrow::Cow;
use std::collections::BTreeSet;
use std::fmt;

/// The first difference between an expected and an actual message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldDifference {
    /// Proto field path, e.g. `candidates[2].length_m`; `(message)` or `(encoding)` at the root.
    pub path: String,
    /// The expected value, rendered.
    pub expected: String,
    /// The actual value, rendered.
    pub actual: String,
}

impl fmt::Display for FieldDifference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: expected {} got {}",
            self.path, self.expected, self.actual
        )
    }
}

/// The first difference between two encoded `message_type` messages, or `None` if the bytes are
/// equal.
pub fn first_difference(
    pool: &DescriptorPool,
    message_type: &str,
    expected: &[u8],
    actual: &[u8],
) -> Option<FieldDifference> {
    if expected == actual {
        return None;
    }
    let root = |expected: String, actual: String| FieldDifference {
        path: "(message)".to_owned(),
        expected,
        actual,
    };
    let Some(desc) = pool.get_message_by_name(message_type) else {
        return Some(root(
            format!("{} bytes of unknown type `{message_type}`", expected.len()),
            format!("{} bytes", actual.len()),
        ));
    };
    let decoded = (
        DynamicMessage::decode(desc.clone(), expected),
        DynamicMessage::decode(desc, actual),
    );
    let (expected_msg, actual_msg) = match decoded {
        (Ok(e), Ok(a)) => (e, a),
        (e, a) => {
            let show = |r: Result<DynamicMessage, prost::DecodeError>, len: usize| match r {
                Ok(_) => format!("{len} bytes"),
                Err(err) => format!("undecodable {len} bytes ({err})"),
            };
            return Some(root(show(e, expected.len()), show(a, actual.len())));
        }
    };
    if let Some(d) = diff_message("", &expected_msg, &actual_msg) {
        return Some(d);
    }
    let offset = expected
        .iter()
        .zip(actual)
        .position(|(e, a)| e != a)
        .unwrap_or(expected.len().min(actual.len()));
    Some(FieldDifference {
        path: "(encoding)".to_owned(),
        expected: format!("{} bytes", expected.len()),
        actual: format!(
            "{} bytes, equal fields, first differing byte at offset {offset}",
            actual.len()
        ),
    })
}

fn join(path: &str, field: &str) -> String {
    if path.is_empty() {
        field.to_owned()
    } else {
        format!("{path}.{field}")
    }
}

fn difference(path: String, expected: String, actual: String) -> Option<FieldDifference> {
    Some(FieldDifference {
        path,
        expected,
        actual,
    })
}

/// Two floats whose bits differ, each given as (`Debug` text, hex bits): the texts, with the
/// bits added when the texts alone read the same (NaNs with different payloads).
fn float_difference(
    path: String,
    (expected, expected_bits): (String, String),
    (actual, actual_bits): (String, String),
) -> Option<FieldDifference> {
    if expected == actual {
        difference(
            path,
            format!("{expected} (bits {expected_bits})"),
            format!("{actual} (bits {actual_bits})"),
        )
    } else {
        difference(path, expected, actual)
    }
}

fn diff_message(
    path: &str,
    expected: &DynamicMessage,
    actual: &DynamicMessage,
) -> Option<FieldDifference> {
    let desc = expected.descriptor();
    let mut fields: Vec<FieldDescriptor> = desc.fields().collect();
    fields.sort_by_key(FieldDescriptor::number);
    for field in &fields {
        let field_path = join(path, field.name());
        if field.supports_presence() {
            match (expected.has_field(field), actual.has_field(field)) {
                (false, false) => continue,
                (true, false) => {
                    return difference(
                        field_path,
                        render(&expected.get_field(field), field),
                        "<absent>".to_owned(),
                    );
                }
                (false, true) => {
                    return difference(
                        field_path,
                        "<absent>".to_owned(),
                        render(&actual.get_field(field), field),
                    );
                }
                (true, true) => {}
            }
        }
        let (e, a) = (expected.get_field(field), actual.get_field(field));
        if let Some(d) = diff_value(field_path, field, &e, &a) {
            return Some(d);
        }
    }
    diff_unknown(path, expected, actual)
}

fn diff_value(
    path: String,
    field: &FieldDescriptor,
    expected: &Value,
    actual: &Value,
) -> Option<FieldDifference> {
    match (expected, actual) {
        (Value::List(e), Value::List(a)) => {
            for (i, (ev, av)) in e.iter().zip(a).enumerate() {
                if let Some(d) = diff_single(format!("{path}[{i}]"), field, ev, av) {
                    return Some(d);
                }
            }
            if e.len() != a.len() {
                return difference(
                    path,
                    format!("{} elements", e.len()),
                    format!("{} elements", a.len()),
                );
            }
            None
        }
        (Value::Map(e), Value::Map(a)) => {
            let value_field = match field.kind() {
                Kind::Message(entry) => entry.map_entry_value_field(),
                _ => return None,
            };
            let keys: BTreeSet<&MapKey> = e.keys().chain(a.keys()).collect();
            for key in keys {
                let key_path = format!("{path}[{}]", render_key(key));
                match (e.get(key), a.get(key)) {
                    (Some(ev), Some(av)) => {
                        if let Some(d) = diff_single(key_path, &value_field, ev, av) {
                            return Some(d);
                        }
                    }
                    (Some(ev), None) => {
                        return difference(key_path, render(ev, &value_field), "<absent>".into());
                    }
                    (None, Some(av)) => {
                        return difference(key_path, "<absent>".into(), render(av, &value_field));
                    }
                    (None, None) => {}
                }
            }
            None
        }
        _ => diff_single(path, field, expected, actual),
    }
}

fn diff_single(
    path: String,
    field: &FieldDescriptor,
    expected: &Value,
    actual: &Value,
) -> Option<FieldDifference> {
    match (expected, actual) {
        (Value::Message(e), Value::Message(a)) => diff_message(&path, e, a),
        (Value::F64(e), Value::F64(a)) if e.to_bits() == a.to_bits() => None,
        (Value::F32(e), Value::F32(a)) if e.to_bits() == a.to_bits() => None,
        (Value::F64(e), Value::F64(a)) => float_difference(
            path,
            (format!("{e:?}"), format!("{:#018x}", e.to_bits())),
            (format!("{a:?}"), format!("{:#018x}", a.to_bits())),
        ),
        (Value::F32(e), Value::F32(a)) => float_difference(
            path,
            (format!("{e:?}"), format!("{:#010x}", e.to_bits())),
            (format!("{a:?}"), format!("{:#010x}", a.to_bits())),
        ),
        (e, a) if e == a => None,
        (e, a) => difference(path, render(e, field), render(a, field)),
    }
}

fn diff_unknown(
    path: &str,
    expected: &DynamicMessage,
    actual: &DynamicMessage,
) -> Option<FieldDifference> {
    let encode = |m: &DynamicMessage| -> Vec<(u32, Vec<u8>)> {
        m.unknown_fields()
            .map(|f| {
                let mut buf = Vec::new();
                f.encode(&mut buf);
                (f.number(), buf)
            })
            .collect()
    };
    let (e, a) = (encode(expected), encode(actual));
    let count = e.len().max(a.len());
    for i in 0..count {
        let (ef, af) = (e.get(i), a.get(i));
        if ef != af {
            let number = ef.or(af).map_or(0, |(n, _)| *n);
            let show = |f: Option<&(u32, Vec<u8>)>| {
                f.map_or_else(
                    || "<absent>".to_owned(),
                    |(n, b)| format!("field {n} {}", hex(b)),
                )
            };
            return difference(
                join(path, &format!("(unknown field {number})")),
                show(ef),
                show(af),
            );
        }
    }
    None
}

fn render_key(key: &MapKey) -> String {
    match key {
        MapKey::Bool(v) => v.to_string(),
        MapKey::I32(v) => v.to_string(),
        MapKey::I64(v) => v.to_string(),
        MapKey::U32(v) => v.to_string(),
        MapKey::U64(v) => v.to_string(),
        MapKey::String(v) => format!("{v:?}"),
    }
}

fn hex(bytes: &[u8]) -> String {
    const SHOWN: usize = 32;
    let mut out = String::from("0x");
    for b in bytes.iter().take(SHOWN) {
        out.push_str(&format!("{b:02x}"));
    }
    if bytes.len() > SHOWN {
        out.push_str(&format!("… ({} bytes)", bytes.len()));
    }
    out
}

/// A value as the diff prints it (enums by name when known, messages abbreviated).
pub(crate) fn render(value: &Value, field: &FieldDescriptor) -> String {
    match value {
        Value::Bool(v) => v.to_string(),
        Value::I32(v) => v.to_string(),
        Value::I64(v) => v.to_string(),
        Value::U32(v) => v.to_string(),
        Value::U64(v) => v.to_string(),
        Value::F32(v) => format!("{v:?}"),
        Value::F64(v) => format!("{v:?}"),
        Value::String(v) => format!("{v:?}"),
        Value::Bytes(v) => hex(v),
        Value::EnumNumber(n) => match field.kind() {
            Kind::Enum(e) => e
                .get_value(*n)
                .map_or_else(|| n.to_string(), |v| format!("{} ({n})", v.name())),
            _ => n.to_string(),
        },
        Value::Message(m) => render_message_brief(m),
        Value::List(items) => format!("{} elements", items.len()),
        Value::Map(entries) => format!("{} entries", entries.len()),
    }
}

/// `Type { a: 1, b: "x", c: {..} }` with scalar fields only, for diffs and summaries.
pub(crate) fn render_message_brief(message: &DynamicMessage) -> String {
    let desc: MessageDescriptor = message.descriptor();
    let mut parts = Vec::new();
    let mut fields: Vec<FieldDescriptor> = desc.fields().collect();
    fields.sort_by_key(FieldDescriptor::number);
    for field in &fields {
        if !message.has_field(field) {
            continue;
        }
        let value: Cow<'_, Value> = message.get_field(field);
        let shown = match &*value {
            Value::Message(_) => "{..}".to_owned(),
            other => render(other, field),
        };
        parts.push(format!("{}: {shown}", field.name()));
    }
    format!("{} {{ {} }}", desc.name(), parts.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_api::{DESCRIPTOR_SET, pb, plan_response};
    use prost::Message;

    fn pool() -> DescriptorPool {
        DescriptorPool::decode(DESCRIPTOR_SET).unwrap()
    }

    const PLAN: &str = "holoplan.v1.PlanCandidatesResponse";

    fn diff(e: &impl Message, a: &impl Message) -> Option<FieldDifference> {
        first_difference(&pool(), PLAN, &e.encode_to_vec(), &a.encode_to_vec())
    }

    fn show(d: Option<FieldDifference>) -> String {
        d.map(|d| d.to_string()).unwrap_or_default()
    }

    #[test]
    fn equal_bytes_are_equal() {
        let m = plan_response();
        assert_eq!(diff(&m, &m), None);
    }

    #[test]
    fn names_the_nested_field_and_both_values() {
        let (mut e, mut a) = (plan_response(), plan_response());
        e.candidates[2].length_m = 1.2345;
        a.candidates[2].length_m = 1.2346;
        assert_eq!(
            show(diff(&e, &a)),
            "candidates[2].length_m: expected 1.2345 got 1.2346"
        );
        let mut a = plan_response();
        if let Some(p) = a.candidates[1].waypoints[3].position.as_mut() {
            p.x = 0.3; // was 3.0 * 0.1
        }
        assert_eq!(
            show(diff(&plan_response(), &a)),
            "candidates[1].waypoints[3].position.x: expected 0.30000000000000004 got 0.3"
        );
    }

    #[test]
    fn reports_the_earliest_field_by_number() {
        let (e, mut a) = (plan_response(), plan_response());
        a.seed = 8; // field 3
        a.candidates[0].id = 5; // field 2, earlier
        assert_eq!(show(diff(&e, &a)), "candidates[0].id: expected 0 got 5");
        let mut a = plan_response();
        a.plan_id = 2;
        a.seed = 9;
        assert_eq!(show(diff(&e, &a)), "plan_id: expected 1 got 2");
    }

    #[test]
    fn walks_fields_by_number_not_declaration() {
        let e = pb::Shuffled { late: 1, early: 1 }.encode_to_vec();
        let a = pb::Shuffled { late: 2, early: 2 }.encode_to_vec();
        let d = first_difference(&pool(), "holoplan.v1.Shuffled", &e, &a).unwrap();
        assert_eq!(d.to_string(), "early: expected 1 got 2");
    }

    #[test]
    fn floats_show_bits_when_the_text_is_equal() {
        let (mut e, mut a) = (plan_response(), plan_response());
        e.candidates[0].length_m = f64::NAN;
        a.candidates[0].length_m = f64::from_bits(f64::NAN.to_bits() | 1);
        let d = diff(&e, &a).unwrap();
        assert_eq!(d.path, "candidates[0].length_m");
        assert_eq!(
            d.expected,
            format!("NaN (bits {:#018x})", f64::NAN.to_bits())
        );
        assert_eq!(
            d.actual,
            format!("NaN (bits {:#018x})", f64::NAN.to_bits() | 1)
        );
        let mut a = plan_response();
        a.candidates[0].waypoints[0].speed = 0.25f32.next_up();
        assert_eq!(
            show(diff(&plan_response(), &a)),
            format!(
                "candidates[0].waypoints[0].speed: expected 0.25 got {:?}",
                0.25f32.next_up()
            )
        );
        // Equal values are equal by bits, so 0.0 and -0.0 differ (prost never writes -0.0 in
        // proto3, another writer may).
        let negative_zero_x = [0x09, 0, 0, 0, 0, 0, 0, 0, 0x80];
        let d = first_difference(&pool(), "holoplan.v1.Vec3", &[], &negative_zero_x).unwrap();
        assert_eq!(d.to_string(), "x: expected 0.0 got -0.0");
    }

    #[test]
    fn lists_compare_by_index_then_length() {
        let e = plan_response();
        let mut a = plan_response();
        a.candidates.pop();
        assert_eq!(
            show(diff(&e, &a)),
            "candidates: expected 3 elements got 2 elements"
        );
    }

    #[test]
    fn maps_compare_in_key_order() {
        let (e, mut a) = (plan_response(), plan_response());
        a.candidates[1].costs.insert("length".into(), 9.0);
        a.candidates[1].costs.insert("clearance".into(), 0.5);
        assert_eq!(
            show(diff(&e, &a)),
            "candidates[1].costs[\"clearance\"]: expected 0.05 got 0.5"
        );
        let mut a = plan_response();
        a.candidates[1].costs.insert("aaa".into(), 1.0);
        assert_eq!(
            show(diff(&e, &a)),
            "candidates[1].costs[\"aaa\"]: expected <absent> got 1.0"
        );
    }

    #[test]
    fn enums_oneofs_bytes_and_presence() {
        let e = plan_response();
        let mut a = plan_response();
        a.candidates[0].status = pb::CandidateStatus::NoPath as i32;
        assert_eq!(
            show(diff(&e, &a)),
            "candidates[0].status: expected CANDIDATE_STATUS_FOUND (1) got CANDIDATE_STATUS_NO_PATH (2)"
        );
        let mut a = plan_response();
        a.candidates[0].origin = Some(pb::candidate::Origin::ImportedFrom("x".into()));
        assert_eq!(
            show(diff(&e, &a)),
            "candidates[0].rrt_iterations: expected 4000 got <absent>"
        );
        let mut a = plan_response();
        a.candidates[1].fingerprint = vec![1, 2];
        assert_eq!(
            show(diff(&e, &a)),
            "candidates[1].fingerprint: expected 0x01010101 got 0x0102"
        );
        let mut a = plan_response();
        a.candidates[0].waypoints[1].position = None;
        assert_eq!(
            show(diff(&e, &a)),
            "candidates[0].waypoints[1].position: expected Vec3 { x: 0.1, z: 0.5 } got <absent>"
        );
    }

    #[test]
    fn unknown_fields_compare_as_bytes() {
        let m = pb::SelectPathRequest {
            plan_id: 1,
            candidate_id: 2,
        }
        .encode_to_vec();
        let mut e = m.clone();
        e.extend([0xf8, 0x06, 0x01]); // field 111, varint 1
        let mut a = m.clone();
        a.extend([0xf8, 0x06, 0x02]);
        let d = first_difference(&pool(), "holoplan.v1.SelectPathRequest", &e, &a).unwrap();
        assert_eq!(d.path, "(unknown field 111)");
        assert_eq!(d.expected, "field 111 0xf80601");
        assert_eq!(d.actual, "field 111 0xf80602");
        let d = first_difference(&pool(), "holoplan.v1.SelectPathRequest", &e, &m).unwrap();
        assert_eq!(d.actual, "<absent>");
    }

    #[test]
    fn differing_bytes_never_compare_equal() {
        // The same fields in the other order: decodes equal, bytes differ.
        let forward = [0x08, 0x01, 0x10, 0x02];
        let backward = [0x10, 0x02, 0x08, 0x01];
        let d = first_difference(
            &pool(),
            "holoplan.v1.SelectPathRequest",
            &forward,
            &backward,
        )
        .unwrap();
        assert_eq!(d.path, "(encoding)");
        assert!(d.actual.contains("offset 0"), "{d}");
        let d =
            first_difference(&pool(), "holoplan.v1.SelectPathRequest", &forward, &[0xff]).unwrap();
        assert_eq!(d.path, "(message)");
        assert!(d.actual.starts_with("undecodable 1 bytes"), "{d}");
        let d = first_difference(&pool(), "no.Such", &forward, &backward).unwrap();
        assert_eq!(d.path, "(message)");
    }

    proptest::proptest! {
        /// Differing bytes always yield a difference, equal bytes never, and a changed float
        /// is named by its path with both values printed so they parse back to the same bits.
        #[test]
        fn reports_a_difference_iff_the_bytes_differ(
            index in 0usize..3,
            e_bits in proptest::num::u64::ANY,
            a_bits in proptest::num::u64::ANY,
        ) {
            let (mut e, mut a) = (plan_response(), plan_response());
            e.candidates[index].length_m = f64::from_bits(e_bits);
            a.candidates[index].length_m = f64::from_bits(a_bits);
            let (eb, ab) = (e.encode_to_vec(), a.encode_to_vec());
            let d = first_difference(&pool(), PLAN, &eb, &ab);
            proptest::prop_assert_eq!(d.is_some(), eb != ab);
            if let Some(d) = d {
                proptest::prop_assert_eq!(d.path, format!("candidates[{index}].length_m"));
                let (ev, av) = (f64::from_bits(e_bits), f64::from_bits(a_bits));
                if !ev.is_nan() && !av.is_nan() {
                    let parse = |s: &str| s.split(' ').next().unwrap().parse::<f64>().unwrap().to_bits();
                    // prost omits 0.0 and -0.0 alike: an omitted side decodes as 0.0.
                    let expect = |v: f64| if v == 0.0 { 0.0f64.to_bits() } else { v.to_bits() };
                    proptest::prop_assert_eq!(parse(&d.expected), expect(ev));
                    proptest::prop_assert_eq!(parse(&d.actual), expect(av));
                }
            }
        }
    }
}
