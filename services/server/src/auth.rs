//! The operator token: robot-moving RPCs (Execute, CommandGripper, ClearFaults) need
//! `authorization: Bearer <token>` when the server has a token configured; Stop and
//! EmergencyStop never do. The comparison takes the same time whatever the token's prefix, so
//! timing does not leak it.

use tonic::metadata::MetadataMap;

use crate::error::ServiceError;

/// Refuses with UNAUTHENTICATED unless `metadata` carries the configured operator token (when
/// one is configured).
pub fn require_operator(
    expected: Option<&str>,
    metadata: &MetadataMap,
    rpc: &str,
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
            "{rpc} moves the robot: send the operator token as `authorization: Bearer <token>`"
        ))),
        Some(token) if constant_time_eq(token.as_bytes(), expected.as_bytes()) => Ok(()),
        Some(_) => Err(ServiceError::Unauthenticated(format!(
            "{rpc}: wrong operator token"
        ))),
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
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
        ] {
            let e = require_operator(t, &metadata(bad), "Execute").unwrap_err();
            assert!(matches!(e, ServiceError::Unauthenticated(_)), "{bad:?}");
        }
    }
}
