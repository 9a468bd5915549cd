//! gRPC-Web framed by hand over HTTP/1.1, as a headset's gRPC-Web client speaks it: the
//! frames of a request, the data frames and trailers of a response, one call.
#![allow(dead_code, unreachable_pub)]

use bytes::{Buf, BufMut, Bytes, BytesMut};
use http_body_util::{BodyExt, Full};
use hyper_util::client::legacy::{Client, connect::HttpConnector};
use prost::Message;

/// An HTTP/1.1 client.
pub type Http1 = Client<HttpConnector, Full<Bytes>>;

/// A new HTTP/1.1 client.
pub fn http1() -> Http1 {
    Client::builder(hyper_util::rt::TokioExecutor::new()).build_http()
}

/// One gRPC-Web frame: flag byte, big-endian length, payload.
pub fn web_frame(flag: u8, payload: &[u8]) -> Bytes {
    let mut frame = BytesMut::with_capacity(5 + payload.len());
    frame.put_u8(flag);
    frame.put_u32(u32::try_from(payload.len()).unwrap());
    frame.put_slice(payload);
    frame.freeze()
}

/// Splits a gRPC-Web response body into its data frames and its trailer frame's lines.
pub fn web_frames(mut body: Bytes) -> (Vec<Bytes>, Vec<(String, String)>) {
    let mut messages = Vec::new();
    let mut trailers = Vec::new();
    while body.has_remaining() {
        assert!(body.len() >= 5, "a truncated frame header: {body:?}");
        let flag = body.get_u8();
        let len = body.get_u32() as usize;
        assert!(
            body.len() >= len,
            "a truncated frame: {len} > {}",
            body.len()
        );
        let payload = body.split_to(len);
        if flag & 0x80 == 0 {
            messages.push(payload);
        } else {
            let text = std::str::from_utf8(&payload).unwrap();
            for line in text.split("\r\n").filter(|l| !l.is_empty()) {
                let (name, value) = line.split_once(':').unwrap();
                trailers.push((name.trim().to_ascii_lowercase(), value.trim().to_owned()));
            }
        }
    }
    (messages, trailers)
}

/// One gRPC-Web call: `message` posted to `url` (`.../holoplan.v1.HoloPlan/Method`), the whole
/// response body collected (a stream's until it ends).
pub async fn web_call(http1: &Http1, url: String, message: &impl Message) -> http::Response<Bytes> {
    let request = http::Request::post(url)
        .header(http::header::CONTENT_TYPE, "application/grpc-web+proto")
        .header("x-grpc-web", "1")
        .body(Full::new(web_frame(0, &message.encode_to_vec())))
        .unwrap();
    let response = http1.request(request).await.unwrap();
    let (parts, body) = response.into_parts();
    let body = body.collect().await.unwrap().to_bytes();
    http::Response::from_parts(parts, body)
}
