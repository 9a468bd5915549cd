//! The one table from service errors to gRPC status codes (ARCHITECTURE.md, "Errors").
//!
//! Every handler returns [`ServiceError`]; `From<ServiceError> for Status` is the only place a
//! code is chosen, and each row has a test below. UNKNOWN is never produced: anything unexpected
//! is INTERNAL.

use holoplan_proto::convert::FieldError;
use prost::Message;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

/// Everything a holoplan RPC can fail with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServiceError {
    /// Malformed or out-of-range input, or over a request limit.
    #[error(transparent)]
    InvalidArgument(#[from] FieldError),
    /// An unknown session, plan, candidate or trajectory (or another session's).
    #[error("{kind} {id:?} not found")]
    NotFound {
        /// What was looked up: "session", "candidate", ...
        kind: &'static str,
        /// The id given.
        id: String,
    },
    /// The session or robot is in the wrong state for this request.
    #[error("{what}: session is {state}; {needed}")]
    FailedPrecondition {
        /// What was refused.
        what: String,
        /// The current state.
        state: String,
        /// What is needed first.
        needed: String,
        /// Structured details beyond the PreconditionFailure (a refused fit's report).
        details: Vec<prost_types::Any>,
    },
    /// The robot is busy with another trajectory, or an execution stopped or faulted mid-way.
    #[error("{0}")]
    Aborted(String),
    /// The robot is unreachable or its connection was lost.
    #[error("robot unavailable: {0}")]
    Unavailable(String),
    /// Server capacity: too many sessions, load shed.
    #[error("{what}: limit {limit} reached")]
    ResourceExhausted {
        /// What ran out.
        what: &'static str,
        /// The configured limit.
        limit: usize,
    },
    /// The sessions directory is at or over its quota (`--sessions-max-bytes`).
    #[error(
        "sessions directory {dir:?} holds {used_bytes} bytes, at or over its quota of \
         {quota_bytes} bytes (--sessions-max-bytes); move old recordings away"
    )]
    SessionsQuota {
        /// The directory's last path component.
        dir: String,
        /// Bytes in it.
        used_bytes: u64,
        /// The quota.
        quota_bytes: u64,
    },
    /// The sessions directory's file system has no room for a new recording.
    #[error(
        "sessions directory {dir:?} is out of space ({reason}); free some space or move old \
         recordings away"
    )]
    SessionsDiskFull {
        /// The directory's last path component.
        dir: String,
        /// The file system's answer.
        reason: String,
    },
    /// A robot-moving RPC without the right operator token.
    #[error("{0}")]
    Unauthenticated(String),
    /// The call's deadline passed.
    #[error("deadline exceeded: {0}")]
    DeadlineExceeded(String),
    /// A bug.
    #[error("internal error: {0}")]
    Internal(String),
}

impl ServiceError {
    /// A FAILED_PRECONDITION naming the state and what is needed.
    pub fn precondition(
        what: impl Into<String>,
        state: impl Into<String>,
        needed: impl Into<String>,
    ) -> Self {
        Self::precondition_with_details(what, state, needed, Vec::new())
    }

    /// A FAILED_PRECONDITION that also carries structured `details` (packed `Any`s).
    pub fn precondition_with_details(
        what: impl Into<String>,
        state: impl Into<String>,
        needed: impl Into<String>,
        details: Vec<prost_types::Any>,
    ) -> Self {
        Self::FailedPrecondition {
            what: what.into(),
            state: state.into(),
            needed: needed.into(),
            details,
        }
    }

    /// A NOT_FOUND for `kind` `id`.
    pub fn not_found(kind: &'static str, id: impl Into<String>) -> Self {
        Self::NotFound {
            kind,
            id: id.into(),
        }
    }

    /// The gRPC code of this error (the table).
    pub fn code(&self) -> Code {
        match self {
            Self::InvalidArgument(_) => Code::InvalidArgument,
            Self::NotFound { .. } => Code::NotFound,
            Self::FailedPrecondition { .. } => Code::FailedPrecondition,
            Self::Aborted(_) => Code::Aborted,
            Self::Unavailable(_) => Code::Unavailable,
            Self::ResourceExhausted { .. }
            | Self::SessionsQuota { .. }
            | Self::SessionsDiskFull { .. } => Code::ResourceExhausted,
            Self::Unauthenticated(_) => Code::Unauthenticated,
            Self::DeadlineExceeded(_) => Code::DeadlineExceeded,
            Self::Internal(_) => Code::Internal,
        }
    }
}

impl From<ServiceError> for Status {
    fn from(error: ServiceError) -> Self {
        let code = error.code();
        let message = error.to_string();
        match &error {
            ServiceError::InvalidArgument(field) => Status::with_error_details(
                code,
                message,
                ErrorDetails::with_bad_request_violation(field.path.clone(), field.rule.clone()),
            ),
            ServiceError::FailedPrecondition {
                what,
                state,
                needed,
                details,
            } => {
                let violation = tonic_types::pb::PreconditionFailure {
                    violations: vec![tonic_types::pb::precondition_failure::Violation {
                        r#type: "STATE".into(),
                        subject: format!("session/{state}"),
                        description: format!("{what}: {needed}"),
                    }],
                };
                let mut all = vec![prost_types::Any {
                    type_url: "type.googleapis.com/google.rpc.PreconditionFailure".into(),
                    value: violation.encode_to_vec(),
                }];
                all.extend(details.iter().cloned());
                let status = tonic_types::pb::Status {
                    code: code as i32,
                    message: message.clone(),
                    details: all,
                };
                Status::with_details(code, message, status.encode_to_vec().into())
            }
            _ => Status::new(code, message),
        }
    }
}

impl From<holoplan_kortex::DriverError> for ServiceError {
    /// The robot's errors in the table: unreachable is UNAVAILABLE, busy is ABORTED, a faulted
    /// or refusing robot is FAILED_PRECONDITION, a driver bug is INTERNAL.
    fn from(error: holoplan_kortex::DriverError) -> Self {
        use holoplan_kortex::ErrorClass as C;
        // By class, not variant: an error a replay serves from the recording
        // (`DriverError::Recorded`) gets the same code and text as the one recorded.
        let text = error.to_string();
        match error.class() {
            C::Unavailable => Self::Unavailable(text),
            C::Busy => Self::Aborted(text),
            C::Faulted => Self::precondition(
                "robot command",
                "robot faulted",
                format!("{text}; clear the fault first (ClearFaults)"),
            ),
            C::Refused => Self::precondition("robot command", "robot refused", text),
            C::InvalidGripperPosition => Self::InvalidArgument(FieldError {
                path: "command.position".into(),
                rule: "must be in [0, 1]".into(),
            }),
            C::Internal => Self::Internal(text),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use holoplan_proto::convert::FieldPath;

    fn status(e: ServiceError) -> Status {
        e.into()
    }

    #[test]
    fn invalid_argument_names_the_field_and_carries_a_violation() {
        let e = FieldPath::root()
            .field("scene")
            .field("obstacles")
            .index(3)
            .field("box")
            .field("half_extents")
            .field("x")
            .error("must be > 0");
        let s = status(e.into());
        assert_eq!(s.code(), Code::InvalidArgument);
        assert_eq!(
            s.message(),
            "scene.obstacles[3].box.half_extents.x: must be > 0"
        );
        let details = s.get_error_details();
        let br = details.bad_request().expect("bad request detail");
        assert_eq!(
            br.field_violations[0].field,
            "scene.obstacles[3].box.half_extents.x"
        );
    }

    #[test]
    fn not_found_row() {
        let s = status(ServiceError::not_found("session", "abc"));
        assert_eq!(s.code(), Code::NotFound);
        assert!(s.message().contains("session \"abc\""));
    }

    #[test]
    fn failed_precondition_row_names_state_and_need() {
        let s = status(ServiceError::precondition(
            "SolveIK",
            "SESSION_PLANNED",
            "select a candidate first (SelectPath)",
        ));
        assert_eq!(s.code(), Code::FailedPrecondition);
        assert!(s.message().contains("SESSION_PLANNED"));
        assert!(s.message().contains("SelectPath"));
        assert!(s.get_error_details().precondition_failure().is_some());
    }

    #[test]
    fn failed_precondition_carries_extra_details() {
        let extra = prost_types::Any {
            type_url: "type.googleapis.com/holoplan.v1.CalibrationReport".into(),
            value: vec![1, 2, 3],
        };
        let s = status(ServiceError::precondition_with_details(
            "Calibrate refused the fit",
            "SESSION_CREATED",
            "rms too high",
            vec![extra.clone()],
        ));
        let decoded = tonic_types::pb::Status::decode(s.details()).unwrap();
        assert_eq!(decoded.details.len(), 2);
        assert_eq!(decoded.details[1], extra);
        assert!(s.get_error_details().precondition_failure().is_some());
    }

    #[test]
    fn aborted_row() {
        assert_eq!(
            status(ServiceError::Aborted("robot busy".into())).code(),
            Code::Aborted
        );
    }

    #[test]
    fn unavailable_row() {
        assert_eq!(
            status(ServiceError::Unavailable("connection lost".into())).code(),
            Code::Unavailable
        );
    }

    #[test]
    fn resource_exhausted_row() {
        let s = status(ServiceError::ResourceExhausted {
            what: "open sessions",
            limit: 64,
        });
        assert_eq!(s.code(), Code::ResourceExhausted);
        assert!(s.message().contains("64"));
    }

    #[test]
    fn sessions_disk_full_row() {
        let s = status(ServiceError::SessionsDiskFull {
            dir: "sessions".into(),
            reason: "No space left on device (os error 28)".into(),
        });
        assert_eq!(s.code(), Code::ResourceExhausted);
        assert!(
            s.message().contains("\"sessions\" is out of space")
                && s.message().contains("os error 28"),
            "{}",
            s.message()
        );
    }

    #[test]
    fn sessions_quota_row() {
        let s = status(ServiceError::SessionsQuota {
            dir: "sessions".into(),
            used_bytes: 11,
            quota_bytes: 10,
        });
        assert_eq!(s.code(), Code::ResourceExhausted);
        assert!(
            s.message().contains("\"sessions\"") && s.message().contains("quota of 10 bytes"),
            "{}",
            s.message()
        );
    }

    #[test]
    fn unauthenticated_row() {
        assert_eq!(
            status(ServiceError::Unauthenticated("missing token".into())).code(),
            Code::Unauthenticated
        );
    }

    #[test]
    fn deadline_row() {
        assert_eq!(
            status(ServiceError::DeadlineExceeded("planning".into())).code(),
            Code::DeadlineExceeded
        );
    }

    #[test]
    fn internal_row_never_unknown() {
        let s = status(ServiceError::Internal("bug".into()));
        assert_eq!(s.code(), Code::Internal);
    }

    #[test]
    fn robot_errors_map_into_the_table() {
        use holoplan_kortex::DriverError as D;
        let code = |e: D| Status::from(ServiceError::from(e)).code();
        assert_eq!(
            code(D::Disconnected {
                reason: "eof".into()
            }),
            Code::Unavailable
        );
        assert_eq!(code(D::Busy), Code::Aborted);
        assert_eq!(
            code(D::Protocol {
                detail: "bad frame".into()
            }),
            Code::Internal
        );
        assert_eq!(
            code(D::InvalidGripperPosition { value: 2.0 }),
            Code::InvalidArgument
        );
    }

    #[test]
    fn a_recorded_robot_error_answers_as_the_one_recorded() {
        use holoplan_kortex::{DriverError as D, Fault};
        let errors = [
            D::Disconnected {
                reason: "eof".into(),
            },
            D::Timeout {
                what: "Stop",
                timeout_ms: 500,
            },
            D::Busy,
            D::Faulted {
                fault: Fault::EmergencyStop,
            },
            D::Rejected {
                kortex_code: 2,
                sub_code: 7,
                reason: "no".into(),
            },
            D::InvalidGripperPosition { value: 2.0 },
            D::Protocol {
                detail: "bad frame".into(),
            },
        ];
        for error in errors {
            let recorded = D::Recorded {
                class: error.class(),
                text: error.to_string(),
            };
            let (a, b) = (
                Status::from(ServiceError::from(error.clone())),
                Status::from(ServiceError::from(recorded)),
            );
            assert_eq!(
                (a.code(), a.message(), a.details()),
                (b.code(), b.message(), b.details()),
                "{error}"
            );
        }
    }
}
