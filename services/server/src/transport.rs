//! Which transport a call came over, for the handlers that must treat gRPC-Web differently.
//!
//! Contract: [`MarkTransportLayer`] sits outside tonic-web (which rewrites a gRPC-Web request's
//! `content-type` to plain gRPC), removes any `x-holoplan-transport` header a client sent, and
//! sets it to `grpc-web` when the request's content type is a gRPC-Web one. A handler then reads
//! [`is_grpc_web`] from its metadata. A client cannot claim to be gRPC-Web without being one,
//! nor hide that it is.
//!
//! Why it matters: HTTP/1.1 has no keepalive pings, so an Execute over gRPC-Web needs the
//! Heartbeat dead-man signal (see `robot_rpc::execute`).

use std::task::{Context, Poll};

use tonic::metadata::MetadataMap;

/// The header that carries the transport to the handlers.
pub(crate) const TRANSPORT_HEADER: &str = "x-holoplan-transport";
/// Its value for a gRPC-Web call.
pub(crate) const GRPC_WEB: &str = "grpc-web";

/// Whether the call whose metadata this is came over gRPC-Web.
pub(crate) fn is_grpc_web(metadata: &MetadataMap) -> bool {
    metadata
        .get(TRANSPORT_HEADER)
        .is_some_and(|v| v.as_bytes() == GRPC_WEB.as_bytes())
}

/// Marks gRPC-Web requests (see the module's contract).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct MarkTransportLayer;

impl<S> tower::Layer<S> for MarkTransportLayer {
    type Service = MarkTransport<S>;

    fn layer(&self, inner: S) -> Self::Service {
        MarkTransport { inner }
    }
}

/// The service of [`MarkTransportLayer`].
#[derive(Debug, Clone)]
pub(crate) struct MarkTransport<S> {
    inner: S,
}

impl<S, B> tower::Service<http::Request<B>> for MarkTransport<S>
where
    S: tower::Service<http::Request<B>>,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = S::Future;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut request: http::Request<B>) -> Self::Future {
        mark(&mut request);
        self.inner.call(request)
    }
}

fn mark<B>(request: &mut http::Request<B>) {
    let grpc_web = request
        .headers()
        .get(http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|ct| ct.starts_with("application/grpc-web"));
    let headers = request.headers_mut();
    headers.remove(TRANSPORT_HEADER);
    if grpc_web {
        headers.insert(TRANSPORT_HEADER, http::HeaderValue::from_static(GRPC_WEB));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn marked(content_type: &str, claimed: Option<&str>) -> bool {
        let mut builder = http::Request::builder().header(http::header::CONTENT_TYPE, content_type);
        if let Some(claimed) = claimed {
            builder = builder.header(TRANSPORT_HEADER, claimed);
        }
        let mut request = builder.body(()).unwrap();
        mark(&mut request);
        let metadata = MetadataMap::from_headers(request.headers().clone());
        is_grpc_web(&metadata)
    }

    #[test]
    fn every_grpc_web_content_type_is_marked_and_nothing_else() {
        for ct in [
            "application/grpc-web",
            "application/grpc-web+proto",
            "application/grpc-web-text",
            "application/grpc-web-text+proto",
        ] {
            assert!(marked(ct, None), "{ct}");
        }
        for ct in ["application/grpc", "application/grpc+proto", "text/plain"] {
            assert!(!marked(ct, None), "{ct}");
        }
    }

    #[test]
    fn a_client_cannot_forge_or_hide_the_mark() {
        assert!(!marked("application/grpc", Some(GRPC_WEB)), "forged");
        assert!(marked("application/grpc-web", Some("h2")), "hidden");
    }
}
