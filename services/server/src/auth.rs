//! The operator token: robot-moving RPCs (Execute, CommandGripper, ClearFaults) need
//! `authorization: Bearer <token>` when the server has a token configured; Stop and
//! EmergencyStop never do. The presented and the configured token are compared as SHA-256
//! digests with a constant-time equality (`subtle`): the time taken says nothing about how
//! much of the token was right, nor about its length.

use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;
use tonic::metadata::MetadataMap;

use crate::error::ServiceError;

/// Refuses with UNAUTHENTICATED unless `metadata` carries the configured operator token (when
/// one is configured).
pub(crate) fn require_operator(
    expected: Option<&str>,
    metadata: &MetadataMap,
    rpc: &str,
) -> Result<(), ServiceError> {
    require_operator_for(expected, metadata, rpc, &format!("{rpc} moves the robot"))
}

/// [`require_operator`] for a call that needs the token for `why` (a sentence naming the call:
/// "UpdateScene changes the protection zones").
pub(crate) fn require_operator_for(
    expected: Option<&str>,
    metadata: &MetadataMap,
    rpc: &str,
    why: &str,
) -> Result<(), ServiceError> {
    let Some(expected) = expected else {
        return Ok(());
    };
    let given = metadata
        .get("authorization")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    match given {
        None => Err(ServiceError::Unauthenticated(format!(
            "{why}: send the operator token as `authorization: Bearer <token>`"
        ))),
        Some(token) if constant_time_eq(token.as_bytes(), expected.as_bytes()) => Ok(()),
        Some(_) => Err(ServiceError::Unauthenticated(format!(
            "{rpc}: wrong operator token"
        ))),
    }
}

/// Whether `a` and `b` are equal, compared through their SHA-256 digests in constant time
/// (equal-length digests, so neither a prefix nor the length leaks through timing).
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let (a, b) = (Sha256::digest(a), Sha256::digest(b));
    bool::from(a.as_slice().ct_eq(b.as_slice()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metadata(value: Option<&str>) -> MetadataMap {
        let mut m = MetadataMap::new();
        if let Some(v) = value {
            m.insert("authorization", v.parse().unwrap());
        }
        m
    }

    #[test]
    fn no_token_configured_allows_everyone() {
        assert!(require_operator(None, &metadata(None), "Execute").is_ok());
    }

    #[test]
    fn token_must_match() {
        let t = Some("s3cret");
        assert!(require_operator(t, &metadata(Some("Bearer s3cret")), "Execute").is_ok());
        for bad in [
            None,
            Some("Bearer nope"),
            Some("s3cret"),
            Some("Bearer s3cre"),
            Some("Bearer s3cret!"),
        ] {
            let e = require_operator(t, &metadata(bad), "Execute").unwrap_err();
            assert!(matches!(e, ServiceError::Unauthenticated(_)), "{bad:?}");
        }
    }

    #[test]
    fn digest_comparison_is_equality() {
        assert!(constant_time_eq(b"", b""));
        assert!(constant_time_eq(b"token", b"token"));
        assert!(!constant_time_eq(b"token", b"token2"));
        assert!(!constant_time_eq(b"token", b"tokeN"));
        assert!(!constant_time_eq(b"", b"x"));
    }
}
