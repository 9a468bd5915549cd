//! The web operator console: static files served at `/` on the gRPC port.
//!
//! Contract:
//! - A `GET` or `HEAD` request is answered here, from files embedded in the binary at build time
//!   (`services/server/console/`, the vendored three.js and protobuf.js included, and the
//!   `.proto` texts under `/proto/`), so `holoplan serve` needs nothing beside itself. Every other
//!   request (gRPC and gRPC-Web are always `POST`) goes to the inner service untouched.
//! - An unknown path is 404 with a plain-text body naming it; nothing is read from disk.
//! - `/console/info.json` tells the page what it cannot guess: whether the server wants the
//!   operator token, the execution heartbeat timeout, and the stream budget the page keeps to
//!   (at most [`MAX_CONSOLE_STREAMS`] open, so a browser's six connections per origin always
//!   leave one for Stop).
//! - The files are public (they hold no secret, and the page asks for the token itself); every
//!   answer forbids framing (`frame-ancestors 'none'`): a page elsewhere must not be able to
//!   overlay the console's buttons (clickjacking a robot).

use std::{
    future::Future,
    pin::Pin,
    task::{Context, Poll},
};

use bytes::Bytes;
use http::{HeaderValue, Method, Request, Response, StatusCode, header};
use http_body_util::Full;

use crate::config::Config;

/// The most server streams the console keeps open at once (WatchRobot, WatchSelection, and one
/// of StreamCandidates or Execute). Browsers allow six HTTP/1.1 connections per origin; the page
/// also caps its unary calls at two, so a Stop never waits for a connection.
pub(crate) const MAX_CONSOLE_STREAMS: usize = 3;

/// One embedded file.
struct Asset {
    path: &'static str,
    content_type: &'static str,
    bytes: &'static [u8],
}

macro_rules! asset {
    ($path:literal, $file:literal, $content_type:expr) => {
        Asset {
            path: $path,
            content_type: $content_type,
            bytes: include_bytes!(concat!("../console/", $file)),
        }
    };
}

const JS: &str = "text/javascript; charset=utf-8";

/// The console's own files and the vendored libraries, by URL path.
const ASSETS: &[Asset] = &[
    asset!("/", "index.html", "text/html; charset=utf-8"),
    asset!("/index.html", "index.html", "text/html; charset=utf-8"),
    asset!("/console/style.css", "style.css", "text/css; charset=utf-8"),
    asset!("/console/app.js", "app.js", JS),
    asset!("/console/grpc_web.js", "grpc_web.js", JS),
    asset!("/console/schema.js", "schema.js", JS),
    asset!("/console/view3d.js", "view3d.js", JS),
    asset!("/console/kinematics.js", "kinematics.js", JS),
    asset!("/console/drag.js", "drag.js", JS),
    asset!(
        "/console/vendor/three/three.module.js",
        "vendor/three/three.module.js",
        JS
    ),
    asset!(
        "/console/vendor/three/three.core.js",
        "vendor/three/three.core.js",
        JS
    ),
    asset!(
        "/console/vendor/three/OrbitControls.js",
        "vendor/three/OrbitControls.js",
        JS
    ),
    asset!(
        "/console/vendor/protobufjs/protobuf.min.js",
        "vendor/protobufjs/protobuf.min.js",
        JS
    ),
];

/// Where the `.proto` texts are served (`/proto/holoplan/v1/robot.proto`), and their index.
const PROTO_PREFIX: &str = "/proto/";
const PROTO_INDEX: &str = "/proto/index.json";
const INFO: &str = "/console/info.json";

/// Serves the console in front of `inner` (see the module's contract).
#[derive(Debug, Clone)]
pub(crate) struct ConsoleLayer {
    info: Bytes,
}

impl ConsoleLayer {
    /// The console of a server configured by `config`.
    pub(crate) fn new(config: &Config) -> Self {
        let info = serde_json::json!({
            "service": holoplan_proto::SERVICE_NAME,
            "version": env!("CARGO_PKG_VERSION"),
            "operator_token_required": config.operator_token.is_some(),
            "heartbeat_timeout_ms": u64::try_from(config.heartbeat_timeout.as_millis()).unwrap_or(u64::MAX),
            "max_streams": MAX_CONSOLE_STREAMS,
        });
        Self {
            info: Bytes::from(info.to_string()),
        }
    }
}

impl<S> tower::Layer<S> for ConsoleLayer {
    type Service = Console<S>;

    fn layer(&self, inner: S) -> Self::Service {
        Console {
            inner,
            info: self.info.clone(),
        }
    }
}

/// The service of [`ConsoleLayer`].
#[derive(Debug, Clone)]
pub(crate) struct Console<S> {
    inner: S,
    info: Bytes,
}

type BoxFuture<T, E> = Pin<Box<dyn Future<Output = Result<T, E>> + Send>>;

impl<S, B> tower::Service<Request<B>> for Console<S>
where
    S: tower::Service<Request<B>, Response = Response<tonic::body::Body>>,
    S::Future: Send + 'static,
{
    type Response = Response<tonic::body::Body>;
    type Error = S::Error;
    type Future = BoxFuture<Self::Response, Self::Error>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        // The inner routes are always ready; a GET answered here leaves that readiness unused,
        // which tonic's router does not mind.
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: Request<B>) -> Self::Future {
        let method = request.method();
        if method != Method::GET && method != Method::HEAD {
            return Box::pin(self.inner.call(request));
        }
        let head = method == Method::HEAD;
        let response = respond(request.uri().path(), &self.info, head);
        Box::pin(async move { Ok(response) })
    }
}

/// The answer to a `GET` (or, with `head`, a `HEAD`) of `path`.
fn respond(path: &str, info: &Bytes, head: bool) -> Response<tonic::body::Body> {
    match lookup(path, info) {
        Some((content_type, bytes)) => file(StatusCode::OK, content_type, bytes, head),
        None => file(
            StatusCode::NOT_FOUND,
            "text/plain; charset=utf-8",
            Bytes::from(format!(
                "not found: {path} (the console is at /; gRPC calls are POSTs)\n"
            )),
            head,
        ),
    }
}

fn lookup(path: &str, info: &Bytes) -> Option<(&'static str, Bytes)> {
    if path == INFO {
        return Some(("application/json", info.clone()));
    }
    if path == PROTO_INDEX {
        let files: Vec<&str> = holoplan_proto::PROTO_SOURCES
            .iter()
            .map(|(p, _)| *p)
            .collect();
        let index = serde_json::json!({ "files": files });
        return Some(("application/json", Bytes::from(index.to_string())));
    }
    if let Some(name) = path.strip_prefix(PROTO_PREFIX) {
        return holoplan_proto::PROTO_SOURCES
            .iter()
            .find(|(p, _)| *p == name)
            .map(|(_, text)| {
                (
                    "text/plain; charset=utf-8",
                    Bytes::from_static(text.as_bytes()),
                )
            });
    }
    ASSETS
        .iter()
        .find(|a| a.path == path)
        .map(|a| (a.content_type, Bytes::from_static(a.bytes)))
}

fn file(
    status: StatusCode,
    content_type: &'static str,
    bytes: Bytes,
    head: bool,
) -> Response<tonic::body::Body> {
    let length = bytes.len();
    let body = if head {
        tonic::body::Body::empty()
    } else {
        tonic::body::Body::new(Full::new(bytes))
    };
    let mut response = Response::new(body);
    *response.status_mut() = status;
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    headers.insert(header::CONTENT_LENGTH, HeaderValue::from(length));
    // The binary is the version: a new server must not be shown with yesterday's script.
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    headers.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    headers.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static("frame-ancestors 'none'"),
    );
    headers.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    response
}

#[cfg(test)]
mod tests {
    use super::*;
    use http_body_util::BodyExt;
    use std::convert::Infallible;
    use tower::{Layer, Service, ServiceExt};

    fn test_config() -> Config {
        Config::new(
            "127.0.0.1:0".parse().unwrap(),
            std::env::temp_dir().join("holoplan-console-test"),
        )
    }

    /// An inner service that answers every call 418, to tell where a request went.
    #[derive(Clone)]
    struct Teapot;

    impl tower::Service<Request<()>> for Teapot {
        type Response = Response<tonic::body::Body>;
        type Error = Infallible;
        type Future = std::future::Ready<Result<Self::Response, Infallible>>;
        fn poll_ready(&mut self, _: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
            Poll::Ready(Ok(()))
        }
        fn call(&mut self, _: Request<()>) -> Self::Future {
            let mut r = Response::new(tonic::body::Body::empty());
            *r.status_mut() = StatusCode::IM_A_TEAPOT;
            std::future::ready(Ok(r))
        }
    }

    async fn call(method: Method, path: &str, config: &Config) -> (StatusCode, String, Vec<u8>) {
        let mut console = ConsoleLayer::new(config).layer(Teapot);
        let request = Request::builder()
            .method(method)
            .uri(path)
            .body(())
            .unwrap();
        let response = console.ready().await.unwrap().call(request).await.unwrap();
        let status = response.status();
        let content_type = response
            .headers()
            .get(header::CONTENT_TYPE)
            .map(|v| v.to_str().unwrap().to_owned())
            .unwrap_or_default();
        let body = response.into_body().collect().await.unwrap().to_bytes();
        (status, content_type, body.to_vec())
    }

    #[tokio::test]
    async fn the_page_its_scripts_and_the_schema_are_served() {
        let config = test_config();
        let (status, content_type, body) = call(Method::GET, "/", &config).await;
        assert_eq!(status, StatusCode::OK);
        assert_eq!(content_type, "text/html; charset=utf-8");
        let page = String::from_utf8(body).unwrap();
        // Every script and style the page names is one this module serves.
        for reference in page
            .split(['"', '\''])
            // (an import map's prefix, ending in `/`, names a folder)
            .filter(|s| s.starts_with("/console/") && !s.ends_with('/'))
        {
            let (status, ..) = call(Method::GET, reference, &config).await;
            assert_eq!(status, StatusCode::OK, "{reference} is named by the page");
        }
        for asset in ASSETS {
            let (status, content_type, body) = call(Method::GET, asset.path, &config).await;
            assert_eq!(status, StatusCode::OK, "{}", asset.path);
            assert_eq!(content_type, asset.content_type);
            assert_eq!(body, asset.bytes);
        }
        let (status, _, body) = call(Method::GET, PROTO_INDEX, &config).await;
        assert_eq!(status, StatusCode::OK);
        let index: serde_json::Value = serde_json::from_slice(&body).unwrap();
        let files = index["files"].as_array().unwrap();
        assert_eq!(files.len(), holoplan_proto::PROTO_SOURCES.len());
        for file in files {
            let (status, _, body) = call(
                Method::GET,
                &format!("/proto/{}", file.as_str().unwrap()),
                &config,
            )
            .await;
            assert_eq!(status, StatusCode::OK);
            assert!(
                String::from_utf8(body)
                    .unwrap()
                    .contains("package holoplan.v1;")
            );
        }
    }

    #[tokio::test]
    async fn info_says_whether_the_token_is_wanted() {
        let open = test_config();
        let (_, content_type, body) = call(Method::GET, INFO, &open).await;
        assert_eq!(content_type, "application/json");
        let info: serde_json::Value = serde_json::from_slice(&body).unwrap();
        assert_eq!(info["operator_token_required"], false);
        assert_eq!(info["max_streams"], MAX_CONSOLE_STREAMS);
        assert_eq!(
            info["heartbeat_timeout_ms"],
            u64::try_from(open.heartbeat_timeout.as_millis()).unwrap()
        );
        let guarded = Config {
            operator_token: Some("secret".into()),
            ..test_config()
        };
        let (_, _, body) = call(Method::GET, INFO, &guarded).await;
        let text = String::from_utf8(body).unwrap();
        assert!(text.contains("\"operator_token_required\":true"), "{text}");
        assert!(!text.contains("secret"), "the token itself is never served");
    }

    #[tokio::test]
    async fn posts_go_through_and_unknown_paths_are_404() {
        let config = test_config();
        let (status, ..) = call(Method::POST, "/holoplan.v1.HoloPlan/Stop", &config).await;
        assert_eq!(status, StatusCode::IM_A_TEAPOT);
        let (status, ..) = call(Method::POST, "/", &config).await;
        assert_eq!(status, StatusCode::IM_A_TEAPOT);
        let (status, content_type, body) = call(Method::GET, "/etc/passwd", &config).await;
        assert_eq!(status, StatusCode::NOT_FOUND);
        assert_eq!(content_type, "text/plain; charset=utf-8");
        assert!(String::from_utf8(body).unwrap().contains("/etc/passwd"));
        let (status, ..) = call(Method::GET, "/proto/../Cargo.toml", &config).await;
        assert_eq!(status, StatusCode::NOT_FOUND);
    }

    #[tokio::test]
    async fn head_has_the_headers_and_no_body() {
        let config = test_config();
        let mut console = ConsoleLayer::new(&config).layer(Teapot);
        let request = Request::builder()
            .method(Method::HEAD)
            .uri("/")
            .body(())
            .unwrap();
        let response = console.ready().await.unwrap().call(request).await.unwrap();
        assert_eq!(response.status(), StatusCode::OK);
        let headers = response.headers();
        assert_eq!(headers[header::X_FRAME_OPTIONS], "DENY");
        assert_eq!(
            headers[header::CONTENT_SECURITY_POLICY],
            "frame-ancestors 'none'"
        );
        let length: usize = headers[header::CONTENT_LENGTH]
            .to_str()
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(length, ASSETS[0].bytes.len());
        let body = response.into_body().collect().await.unwrap().to_bytes();
        assert!(body.is_empty());
    }
}
