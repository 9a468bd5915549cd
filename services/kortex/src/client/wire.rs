//! Client-side Kortex TCP framing and header codec.
//!
//! On the stream every frame is `07 78 45 74 52 6F 4B 07` + a big-endian u32 length + the
//! serialized `Kinova.Api.Frame`. The header words (fixed32 in the protobuf, so little-endian
//! inside it) pack:
//! * `frame_info`: version 31..28, frame type 27..24, device 23..16, error 15..12, sub-error 11..0
//! * `message_info`: session id 31..16, message id 15..0
//! * `service_info`: service version 31..28, function uid 27..0 (service id 27..16, function 15..0)
//! * `payload_info`: reserved 31..24, payload length 23..0
//!
//! Deliberately independent of the simulator's codec (`sim_server::wire`): each is written
//! from the protocol facts, and the tests pin both to the same published byte vectors.

use prost::Message;
use tokio::io::{AsyncRead, AsyncReadExt};

use crate::pb::kinova::api::{Frame, Header};

/// The 8 magic bytes before every frame.
pub(crate) const MAGIC: [u8; 8] = [0x07, 0x78, 0x45, 0x74, 0x52, 0x6F, 0x4B, 0x07];
/// Magic plus the length word.
const PREFIX_LEN: usize = 12;
/// Largest frame accepted (1 MiB). Nothing the client asks for comes back near this big; a
/// larger length word is a broken or hostile peer, refused before anything is allocated.
pub(crate) const MAX_FRAME_LEN: usize = 1 << 20;

/// Frame type: request.
pub(crate) const FRAME_REQUEST: u8 = 1;
/// Frame type: response.
pub(crate) const FRAME_RESPONSE: u8 = 3;
/// Frame type: notification.
pub(crate) const FRAME_NOTIFICATION: u8 = 5;

const HEADER_VERSION: u32 = 1;
const SERVICE_VERSION: u32 = 1;

/// The decoded fields of a frame header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct HeaderFields {
    pub(crate) frame_type: u8,
    pub(crate) device_id: u8,
    pub(crate) error_code: u8,
    pub(crate) error_sub_code: u16,
    pub(crate) session_id: u16,
    pub(crate) message_id: u16,
    pub(crate) function_uid: u32,
    pub(crate) payload_len: u32,
}

impl HeaderFields {
    /// Service id (bits 27..16 of service_info).
    pub(crate) fn service_id(&self) -> u16 {
        // Masked to 12 bits, so the cast is lossless.
        ((self.function_uid >> 16) & 0x0FFF) as u16
    }
}

/// Packs the header words of a request.
pub(crate) fn request_header(
    session_id: u16,
    message_id: u16,
    function_uid: u32,
    payload_len: u32,
) -> Header {
    Header {
        frame_info: (HEADER_VERSION << 28) | (u32::from(FRAME_REQUEST) << 24),
        message_info: (u32::from(session_id) << 16) | u32::from(message_id),
        service_info: (SERVICE_VERSION << 28) | (function_uid & 0x0FFF_FFFF),
        payload_info: payload_len & 0x00FF_FFFF,
    }
}

/// Unpacks the header words.
pub(crate) fn parse_header(header: &Header) -> HeaderFields {
    let f = header.frame_info;
    let m = header.message_info;
    // Each field is masked to its width before the narrowing cast.
    HeaderFields {
        frame_type: ((f >> 24) & 0x0F) as u8,
        device_id: ((f >> 16) & 0xFF) as u8,
        error_code: ((f >> 12) & 0x0F) as u8,
        error_sub_code: (f & 0x0FFF) as u16,
        session_id: (m >> 16) as u16,
        message_id: (m & 0xFFFF) as u16,
        function_uid: header.service_info & 0x0FFF_FFFF,
        payload_len: header.payload_info & 0x00FF_FFFF,
    }
}

/// The serialized `Frame` of a request.
pub(crate) fn encode_request_frame(
    session_id: u16,
    message_id: u16,
    function_uid: u32,
    payload: &[u8],
) -> Vec<u8> {
    let payload_len = u32::try_from(payload.len()).unwrap_or(u32::MAX);
    let frame = Frame {
        header: Some(request_header(
            session_id,
            message_id,
            function_uid,
            payload_len,
        )),
        payload: payload.to_vec(),
    };
    frame.encode_to_vec()
}

/// The TCP bytes of a request: prefix + frame.
pub(crate) fn encode_request(
    session_id: u16,
    message_id: u16,
    function_uid: u32,
    payload: &[u8],
) -> Vec<u8> {
    let frame = encode_request_frame(session_id, message_id, function_uid, payload);
    let mut out = Vec::with_capacity(PREFIX_LEN + frame.len());
    out.extend_from_slice(&MAGIC);
    let len = u32::try_from(frame.len()).unwrap_or(u32::MAX);
    out.extend_from_slice(&len.to_be_bytes());
    out.extend_from_slice(&frame);
    out
}

/// Why reading a frame failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ReadError {
    /// The peer closed the stream at a frame boundary.
    #[error("connection closed by the robot")]
    Closed,
    /// I/O error (including EOF inside a frame).
    #[error("read failed: {0}")]
    Io(#[from] std::io::Error),
    /// The prefix did not start with the magic bytes.
    #[error("bad magic {0:02x?}")]
    BadMagic([u8; 8]),
    /// The length word is over the limit.
    #[error("frame header announces {0} bytes, over the {MAX_FRAME_LEN}-byte limit")]
    TooLarge(usize),
    /// The frame did not decode.
    #[error("frame decoding failed: {0}")]
    Decode(#[from] prost::DecodeError),
}

/// Reads one frame. Cancel-unsafe: use from a dedicated reader task.
pub(crate) async fn read_frame<R: AsyncRead + Unpin>(reader: &mut R) -> Result<Frame, ReadError> {
    let mut prefix = [0u8; PREFIX_LEN];
    let first = reader.read(&mut prefix).await?;
    if first == 0 {
        return Err(ReadError::Closed);
    }
    if first < PREFIX_LEN {
        reader.read_exact(&mut prefix[first..]).await?;
    }
    let (magic, len) = prefix.split_at(8);
    let mut magic_bytes = [0u8; 8];
    magic_bytes.copy_from_slice(magic);
    if magic_bytes != MAGIC {
        return Err(ReadError::BadMagic(magic_bytes));
    }
    let mut len_bytes = [0u8; 4];
    len_bytes.copy_from_slice(len);
    let len = usize::try_from(u32::from_be_bytes(len_bytes)).unwrap_or(usize::MAX);
    if len > MAX_FRAME_LEN {
        return Err(ReadError::TooLarge(len));
    }
    let mut body = vec![0u8; len];
    reader.read_exact(&mut body).await?;
    Ok(Frame::decode(body.as_slice())?)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::pb::kinova::api::session::CreateSessionInfo;

    /// The bytes of a hex dump written as in the protocol notes (`"0a 05 61"`).
    pub(crate) fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    // The protocol notes' section 1.7 vectors, verbatim.
    const PAYLOAD: &str = "0a 05 61 64 6d 69 6e 10 e0 d4 03 1a 05 61 64 6d 69 6e 20 d0 0f";
    const FRAME_HEAD: &str =
        "0a 14 0d 00 00 00 11 15 01 00 00 00 1d 01 00 01 10 25 15 00 00 00 12 15";
    const TCP_PREFIX: &str = "07 78 45 74 52 6f 4b 07 00 00 00 2d";
    const SUCCESS: &str = "0a 0f 0d 00 00 00 13 15 01 00 05 00 1d 01 00 01 10";

    fn create_session_payload() -> Vec<u8> {
        CreateSessionInfo {
            username: "admin".to_owned(),
            session_inactivity_timeout: 60000,
            password: "admin".to_owned(),
            connection_inactivity_timeout: 2000,
        }
        .encode_to_vec()
    }

    #[test]
    fn create_session_payload_matches_vector() {
        assert_eq!(create_session_payload(), hex(PAYLOAD));
    }

    #[test]
    fn request_frame_and_tcp_bytes_match_vector() {
        let payload = create_session_payload();
        let mut frame = hex(FRAME_HEAD);
        frame.extend(hex(PAYLOAD));
        assert_eq!(frame.len(), 45);
        assert_eq!(encode_request_frame(0, 1, 0x10001, &payload), frame);
        let mut tcp = hex(TCP_PREFIX);
        tcp.extend(&frame);
        assert_eq!(encode_request(0, 1, 0x10001, &payload), tcp);
    }

    #[test]
    fn success_response_vector_parses() {
        let frame = Frame::decode(hex(SUCCESS).as_slice()).unwrap();
        let header = frame.header.unwrap();
        assert_eq!(header.frame_info, 0x1300_0000);
        assert_eq!(header.message_info, 0x0005_0001);
        let fields = parse_header(&header);
        assert_eq!(fields.frame_type, FRAME_RESPONSE);
        assert_eq!(fields.session_id, 5);
        assert_eq!(fields.message_id, 1);
        assert_eq!(fields.error_code, 0);
        assert_eq!(fields.function_uid, 0x10001);
        assert_eq!(fields.service_id(), 1);
        assert!(frame.payload.is_empty());
    }

    #[test]
    fn header_fields_round_trip_at_their_widths() {
        let header = Header {
            frame_info: (1 << 28) | (3 << 24) | (0xAB << 16) | (0x3 << 12) | 0xFFF,
            message_info: 0xFFFF_FFFF,
            service_info: (1 << 28) | 0x0FFF_FFFF,
            payload_info: 0xFF12_3456,
        };
        let f = parse_header(&header);
        assert_eq!(
            (f.frame_type, f.device_id, f.error_code, f.error_sub_code),
            (3, 0xAB, 3, 0xFFF)
        );
        assert_eq!((f.session_id, f.message_id), (0xFFFF, 0xFFFF));
        assert_eq!(f.function_uid, 0x0FFF_FFFF);
        assert_eq!(f.payload_len, 0x12_3456);
    }

    #[tokio::test]
    async fn reads_a_frame_split_across_writes_and_rejects_bad_magic() {
        let bytes = encode_request(7, 9, 0x2007E, &[]);
        let (mut a, mut b) = tokio::io::duplex(64);
        let writer = tokio::spawn(async move {
            use tokio::io::AsyncWriteExt;
            for chunk in bytes.chunks(5) {
                a.write_all(chunk).await.unwrap();
            }
            a.write_all(b"\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00")
                .await
                .unwrap();
        });
        let frame = read_frame(&mut b).await.unwrap();
        let f = parse_header(&frame.header.unwrap());
        assert_eq!(
            (f.session_id, f.message_id, f.function_uid),
            (7, 9, 0x2007E)
        );
        assert!(matches!(
            read_frame(&mut b).await,
            Err(ReadError::BadMagic(_))
        ));
        writer.await.unwrap();
        assert!(matches!(read_frame(&mut b).await, Err(ReadError::Closed)));
    }

    #[tokio::test]
    async fn a_length_over_one_mebibyte_is_refused_and_at_the_limit_is_read() {
        let (mut a, mut b) = tokio::io::duplex(64);
        let mut prefix = MAGIC.to_vec();
        let over = u32::try_from(MAX_FRAME_LEN + 1).unwrap();
        prefix.extend_from_slice(&over.to_be_bytes());
        // Only the prefix is ever sent: the reader must refuse from the length word alone.
        tokio::io::AsyncWriteExt::write_all(&mut a, &prefix)
            .await
            .unwrap();
        match read_frame(&mut b).await {
            Err(ReadError::TooLarge(len)) => assert_eq!(len, MAX_FRAME_LEN + 1),
            other => panic!("unexpected {other:?}"),
        }
        // Exactly at the limit: read (and then fails to decode as a frame, which is fine).
        let (mut a, mut b) = tokio::io::duplex(1 << 16);
        let writer = tokio::spawn(async move {
            let mut bytes = MAGIC.to_vec();
            let at = u32::try_from(MAX_FRAME_LEN).unwrap();
            bytes.extend_from_slice(&at.to_be_bytes());
            bytes.extend(std::iter::repeat_n(0xFFu8, MAX_FRAME_LEN));
            tokio::io::AsyncWriteExt::write_all(&mut a, &bytes)
                .await
                .unwrap();
        });
        assert!(matches!(
            read_frame(&mut b).await,
            Err(ReadError::Decode(_))
        ));
        writer.await.unwrap();
    }
}
