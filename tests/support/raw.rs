//! Raw gRPC calls: bytes in, bytes out, so a real client can send what no generated client
//! would (malformed, mutated, oversized requests).
#![allow(dead_code, unreachable_pub)]

use tokio_stream::StreamExt;
use tonic::{Request, Status};

/// Bytes in, bytes out: lets a real client send what no generated client would.
#[derive(Debug, Clone, Copy, Default)]
pub struct RawCodec;

pub struct RawEncoder;
pub struct RawDecoder;

impl tonic::codec::Encoder for RawEncoder {
    type Item = bytes::Bytes;
    type Error = Status;
    fn encode(
        &mut self,
        item: bytes::Bytes,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), Status> {
        bytes::BufMut::put_slice(dst, &item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawDecoder {
    type Item = bytes::Bytes;
    type Error = Status;
    fn decode(
        &mut self,
        src: &mut tonic::codec::DecodeBuf<'_>,
    ) -> Result<Option<bytes::Bytes>, Status> {
        let len = bytes::Buf::remaining(src);
        Ok(Some(bytes::Buf::copy_to_bytes(src, len)))
    }
}

impl tonic::codec::Codec for RawCodec {
    type Encode = bytes::Bytes;
    type Decode = bytes::Bytes;
    type Encoder = RawEncoder;
    type Decoder = RawDecoder;
    fn encoder(&mut self) -> RawEncoder {
        RawEncoder
    }
    fn decoder(&mut self) -> RawDecoder {
        RawDecoder
    }
}

/// Sends `bytes` as the request of unary `rpc` (`/holoplan.v1.HoloPlan/{rpc}`); the answer.
pub async fn unary(
    channel: &tonic::transport::Channel,
    rpc: &str,
    bytes: Vec<u8>,
) -> Result<bytes::Bytes, Status> {
    let mut grpc = tonic::client::Grpc::new(channel.clone());
    grpc.ready()
        .await
        .map_err(|e| Status::unavailable(e.to_string()))?;
    let path = http::uri::PathAndQuery::try_from(format!("/holoplan.v1.HoloPlan/{rpc}")).unwrap();
    grpc.unary(Request::new(bytes::Bytes::from(bytes)), path, RawCodec)
        .await
        .map(tonic::Response::into_inner)
}

/// Sends `bytes` as the request of server-streaming `rpc` and reads the stream to its end;
/// the first error, if any.
pub async fn server_streaming(
    channel: &tonic::transport::Channel,
    rpc: &str,
    bytes: Vec<u8>,
) -> Result<(), Status> {
    let mut grpc = tonic::client::Grpc::new(channel.clone());
    grpc.ready()
        .await
        .map_err(|e| Status::unavailable(e.to_string()))?;
    let path = http::uri::PathAndQuery::try_from(format!("/holoplan.v1.HoloPlan/{rpc}")).unwrap();
    let mut stream = grpc
        .server_streaming(Request::new(bytes::Bytes::from(bytes)), path, RawCodec)
        .await?
        .into_inner();
    while let Some(item) = stream.next().await {
        item?;
    }
    Ok(())
}
