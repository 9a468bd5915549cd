//! Topic names of a session recording, and their parsing on read.

/// Timing records (`CallTiming`); never compared by replay.
pub const TIMING: &str = "/holoplan/timing";
/// Robot feedback served to replay.
pub const ROBOT_FEEDBACK: &str = "/holoplan/robot/feedback";
/// Foxglove scene (`foxglove.SceneUpdate`).
pub const FOXGLOVE_SCENE: &str = "/foxglove/scene";
/// Foxglove transforms (`foxglove.FrameTransform`).
pub const FOXGLOVE_TF: &str = "/foxglove/tf";

/// Which record of a call a topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum CallRecordKind {
    /// `.../request`
    Request,
    /// `.../response`
    Response,
    /// `.../status`
    Status,
}

impl CallRecordKind {
    /// The topic's last segment.
    pub fn suffix(self) -> &'static str {
        match self {
            Self::Request => "request",
            Self::Response => "response",
            Self::Status => "status",
        }
    }
}

/// `/<service>/<rpc>/<kind>`.
pub fn call_topic(service: &str, rpc: &str, kind: CallRecordKind) -> String {
    format!("/{service}/{rpc}/{}", kind.suffix())
}

/// Parses `/<service>/<rpc>/<kind>`, where the service is a dotted (package-qualified) name.
pub fn parse_call_topic(topic: &str) -> Option<(&str, &str, CallRecordKind)> {
    let rest = topic.strip_prefix('/')?;
    let mut parts = rest.split('/');
    let (service, rpc, kind) = (parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || !service.contains('.') || rpc.is_empty() {
        return None;
    }
    let kind = match kind {
        "request" => CallRecordKind::Request,
        "response" => CallRecordKind::Response,
        "status" => CallRecordKind::Status,
        _ => return None,
    };
    Some((service, rpc, kind))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn call_topics_round_trip_and_others_do_not_parse() {
        let t = call_topic(
            "holoplan.v1.HoloPlan",
            "PlanCandidates",
            CallRecordKind::Response,
        );
        assert_eq!(t, "/holoplan.v1.HoloPlan/PlanCandidates/response");
        assert_eq!(
            parse_call_topic(&t),
            Some((
                "holoplan.v1.HoloPlan",
                "PlanCandidates",
                CallRecordKind::Response
            ))
        );
        for other in [
            TIMING,
            ROBOT_FEEDBACK,
            FOXGLOVE_SCENE,
            FOXGLOVE_TF,
            "/a.B/X/reply",
            "/a.B/X/request/more",
        ] {
            assert_eq!(parse_call_topic(other), None, "{other}");
        }
    }
}
