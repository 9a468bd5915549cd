//! Simulator-side Kortex framing, written separately from the client's (`client::wire`) so a
//! mistake in one cannot hide in the other. Incremental: bytes are appended to a buffer and
//! whole frames are cut from it, which keeps the socket read cancel-safe.
//!
//! Stream: magic `"\x07xEtRoK\x07"`, length (u32, network byte order), `Kinova.Api.Frame`.

use bytes::{Buf, BytesMut};
use prost::Message;

use crate::pb::kinova::api::{Frame, Header};

const MAGIC: &[u8; 8] = b"\x07xEtRoK\x07";
const LENGTH_BYTES: usize = 4;
const LIMIT_BYTES: usize = 16 * 1024 * 1024;

/// Frame kinds (bits 27..24 of `frame_info`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    Request,
    Response,
    Notification,
    Other(u32),
}

impl Kind {
    fn code(self) -> u32 {
        match self {
            Kind::Request => 1,
            Kind::Response => 3,
            Kind::Notification => 5,
            Kind::Other(code) => code & 0xF,
        }
    }

    fn from_code(code: u32) -> Self {
        match code {
            1 => Kind::Request,
            3 => Kind::Response,
            5 => Kind::Notification,
            other => Kind::Other(other),
        }
    }
}

/// A header as the simulator sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct SimHeader {
    pub(crate) version: u32,
    pub(crate) kind: Kind,
    pub(crate) device: u32,
    pub(crate) error: u32,
    pub(crate) sub_error: u32,
    pub(crate) session: u32,
    pub(crate) message: u32,
    pub(crate) service_version: u32,
    /// `service_id << 16 | function_id` (28 bits).
    pub(crate) uid: u32,
    pub(crate) payload_length: u32,
}

impl SimHeader {
    pub(crate) fn from_words(h: &Header) -> Self {
        let bits = |word: u32, shift: u32, width: u32| (word >> shift) & ((1u32 << width) - 1);
        Self {
            version: bits(h.frame_info, 28, 4),
            kind: Kind::from_code(bits(h.frame_info, 24, 4)),
            device: bits(h.frame_info, 16, 8),
            error: bits(h.frame_info, 12, 4),
            sub_error: bits(h.frame_info, 0, 12),
            session: bits(h.message_info, 16, 16),
            message: bits(h.message_info, 0, 16),
            service_version: bits(h.service_info, 28, 4),
            uid: bits(h.service_info, 0, 28),
            payload_length: bits(h.payload_info, 0, 24),
        }
    }

    pub(crate) fn to_words(self) -> Header {
        Header {
            frame_info: (self.version & 0xF) << 28
                | self.kind.code() << 24
                | (self.device & 0xFF) << 16
                | (self.error & 0xF) << 12
                | (self.sub_error & 0xFFF),
            message_info: (self.session & 0xFFFF) << 16 | (self.message & 0xFFFF),
            service_info: (self.service_version & 0xF) << 28 | (self.uid & 0x0FFF_FFFF),
            payload_info: self.payload_length & 0x00FF_FFFF,
        }
    }

    /// The answer header to a request: same message, device and uid; `session` as assigned.
    pub(crate) fn response_to(
        request: &SimHeader,
        session: u32,
        error: u32,
        sub_error: u32,
        payload_length: usize,
    ) -> Self {
        Self {
            version: 1,
            kind: Kind::Response,
            device: request.device,
            error,
            sub_error,
            session,
            message: request.message,
            service_version: 1,
            uid: request.uid,
            payload_length: u32::try_from(payload_length).unwrap_or(u32::MAX),
        }
    }

    /// A notification header: `message` carries the subscription handle.
    pub(crate) fn notification(session: u32, handle: u32, uid: u32, payload_length: usize) -> Self {
        Self {
            version: 1,
            kind: Kind::Notification,
            device: 0,
            error: 0,
            sub_error: 0,
            session,
            message: handle,
            service_version: 1,
            uid,
            payload_length: u32::try_from(payload_length).unwrap_or(u32::MAX),
        }
    }
}

/// The stream bytes of a frame with `header` and `payload`.
pub(crate) fn frame_bytes(header: SimHeader, payload: Vec<u8>) -> Vec<u8> {
    let body = Frame {
        header: Some(header.to_words()),
        payload,
    }
    .encode_to_vec();
    let mut out = Vec::with_capacity(MAGIC.len() + LENGTH_BYTES + body.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&u32::try_from(body.len()).unwrap_or(u32::MAX).to_be_bytes());
    out.extend_from_slice(&body);
    out
}

/// A bare frame prefix announcing `length` bytes (fault injection: an oversized frame).
pub(crate) fn prefix_bytes(length: u32) -> Vec<u8> {
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&length.to_be_bytes());
    out
}

/// Why the stream is unusable.
#[derive(Debug, thiserror::Error)]
pub(crate) enum StreamError {
    #[error("stream out of sync (magic mismatch)")]
    Desync,
    #[error("frame length {0} over the limit")]
    Oversized(usize),
    #[error("frame does not decode: {0}")]
    Undecodable(#[from] prost::DecodeError),
}

/// Cuts the next whole frame off the front of `buffer`, if there is one.
pub(crate) fn next_frame(
    buffer: &mut BytesMut,
) -> Result<Option<(SimHeader, Vec<u8>)>, StreamError> {
    let prefix = MAGIC.len() + LENGTH_BYTES;
    if buffer.len() < prefix {
        // A partial magic that already disagrees cannot become a frame.
        let seen = buffer.len().min(MAGIC.len());
        if buffer.get(..seen) != MAGIC.get(..seen) {
            return Err(StreamError::Desync);
        }
        return Ok(None);
    }
    if buffer.get(..MAGIC.len()) != Some(&MAGIC[..]) {
        return Err(StreamError::Desync);
    }
    let length = buffer.get(MAGIC.len()..prefix).map_or(0, |b| {
        b.iter()
            .fold(0usize, |acc, &byte| (acc << 8) | usize::from(byte))
    });
    if length > LIMIT_BYTES {
        return Err(StreamError::Oversized(length));
    }
    if buffer.len() < prefix + length {
        return Ok(None);
    }
    buffer.advance(prefix);
    let body = buffer.split_to(length);
    let frame = Frame::decode(body.freeze())?;
    let header = SimHeader::from_words(&frame.header.unwrap_or_default());
    Ok(Some((header, frame.payload)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn from_hex(text: &str) -> Vec<u8> {
        text.split(' ')
            .filter(|t| !t.is_empty())
            .map(|t| u8::from_str_radix(t, 16).unwrap())
            .collect()
    }

    // Section 1.7 of the protocol notes, verbatim.
    const REQUEST_TCP: &str = "07 78 45 74 52 6f 4b 07 00 00 00 2d \
        0a 14 0d 00 00 00 11 15 01 00 00 00 1d 01 00 01 10 25 15 00 00 00 12 15 \
        0a 05 61 64 6d 69 6e 10 e0 d4 03 1a 05 61 64 6d 69 6e 20 d0 0f";
    const SUCCESS_FRAME: &str = "0a 0f 0d 00 00 00 13 15 01 00 05 00 1d 01 00 01 10";

    #[test]
    fn decodes_the_create_session_vector_byte_by_byte() {
        let bytes = from_hex(REQUEST_TCP);
        let mut buffer = BytesMut::new();
        let mut decoded = None;
        for (i, byte) in bytes.iter().enumerate() {
            buffer.extend_from_slice(&[*byte]);
            let got = next_frame(&mut buffer).unwrap();
            if i + 1 < bytes.len() {
                assert!(got.is_none());
            } else {
                decoded = got;
            }
        }
        let (header, payload) = decoded.unwrap();
        assert_eq!(header.version, 1);
        assert_eq!(header.kind, Kind::Request);
        assert_eq!((header.session, header.message), (0, 1));
        assert_eq!(header.uid, 0x10001);
        assert_eq!(header.payload_length, 21);
        assert_eq!(
            payload,
            from_hex("0a 05 61 64 6d 69 6e 10 e0 d4 03 1a 05 61 64 6d 69 6e 20 d0 0f")
        );
        assert!(buffer.is_empty());
    }

    #[test]
    fn encodes_the_success_response_vector() {
        let bytes = from_hex(REQUEST_TCP);
        let mut buffer = BytesMut::from(bytes.as_slice());
        let (request, _) = next_frame(&mut buffer).unwrap().unwrap();
        let response = SimHeader::response_to(&request, 5, 0, 0, 0);
        let mut expected = vec![0x07, 0x78, 0x45, 0x74, 0x52, 0x6f, 0x4b, 0x07, 0, 0, 0, 17];
        expected.extend(from_hex(SUCCESS_FRAME));
        assert_eq!(frame_bytes(response, Vec::new()), expected);
    }

    #[test]
    fn garbage_is_a_desync_not_a_panic() {
        let mut buffer = BytesMut::from(&b"GET / HTTP/1.1\r\n"[..]);
        assert!(matches!(next_frame(&mut buffer), Err(StreamError::Desync)));
        let mut short = BytesMut::from(&b"\x07x"[..]);
        assert!(next_frame(&mut short).unwrap().is_none());
        let mut huge = BytesMut::from(&b"\x07xEtRoK\x07\xff\xff\xff\xff"[..]);
        assert!(matches!(
            next_frame(&mut huge),
            Err(StreamError::Oversized(_))
        ));
    }
}
