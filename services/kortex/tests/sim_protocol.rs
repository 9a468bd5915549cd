//! The Kortex simulator against hand-made frames (a third, minimal framing written here), so
//! its protocol checks are tested independently of the crate's client.

use holoplan_kortex::pb::kinova::api::common::NotificationHandle;
use holoplan_kortex::pb::kinova::api::session::CreateSessionInfo;
use holoplan_kortex::pb::kinova::api::{Error, Frame, Header};
use holoplan_kortex::{KortexSim, KortexSimConfig};
use prost::Message;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::oneshot;

async fn start() -> (std::net::SocketAddr, oneshot::Sender<()>) {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let sim = KortexSim::new(KortexSimConfig::default()).unwrap();
    let (tx, rx) = oneshot::channel::<()>();
    tokio::spawn(async move {
        sim.serve(listener, async {
            let _ = rx.await;
        })
        .await
        .unwrap();
    });
    (addr, tx)
}

async fn send(socket: &mut TcpStream, session: u32, message: u32, uid: u32, payload: Vec<u8>) {
    let frame = Frame {
        header: Some(Header {
            frame_info: 0x1100_0000,
            message_info: session << 16 | message,
            service_info: 0x1000_0000 | uid,
            payload_info: u32::try_from(payload.len()).unwrap(),
        }),
        payload,
    }
    .encode_to_vec();
    let mut bytes = b"\x07xEtRoK\x07".to_vec();
    bytes.extend_from_slice(&u32::try_from(frame.len()).unwrap().to_be_bytes());
    bytes.extend_from_slice(&frame);
    socket.write_all(&bytes).await.unwrap();
}

async fn receive(socket: &mut TcpStream) -> (Header, Vec<u8>) {
    let mut prefix = [0u8; 12];
    socket.read_exact(&mut prefix).await.unwrap();
    assert_eq!(&prefix[..8], b"\x07xEtRoK\x07");
    let len = u32::from_be_bytes([prefix[8], prefix[9], prefix[10], prefix[11]]);
    let mut body = vec![0u8; len as usize];
    socket.read_exact(&mut body).await.unwrap();
    let frame = Frame::decode(body.as_slice()).unwrap();
    (frame.header.unwrap(), frame.payload)
}

fn sub_code(header: &Header, payload: &[u8]) -> u32 {
    assert_eq!((header.frame_info >> 24) & 0xF, 3, "a response");
    let error = Error::decode(payload).unwrap();
    assert_eq!(
        (header.frame_info >> 12) & 0xF,
        u32::try_from(error.error_code).unwrap()
    );
    assert_eq!(header.frame_info & 0xFFF, error.error_sub_code);
    error.error_sub_code
}

fn login() -> Vec<u8> {
    CreateSessionInfo {
        username: "admin".to_owned(),
        session_inactivity_timeout: 60000,
        password: "admin".to_owned(),
        connection_inactivity_timeout: 2000,
    }
    .encode_to_vec()
}

#[tokio::test(start_paused = true)]
async fn sessions_are_checked_and_responses_echo_the_request() {
    let (addr, _shutdown) = start().await;
    let mut socket = TcpStream::connect(addr).await.unwrap();
    // Before CreateSession: INVALID_SESSION (12).
    send(&mut socket, 0, 1, 0x2007E, Vec::new()).await;
    let (h, p) = receive(&mut socket).await;
    assert_eq!(sub_code(&h, &p), 12);
    assert_eq!(h.message_info & 0xFFFF, 1);
    // CreateSession assigns a non-zero session id, echoes message id and uid.
    send(&mut socket, 0, 2, 0x10001, login()).await;
    let (h, p) = receive(&mut socket).await;
    assert_eq!(h.frame_info, 0x1300_0000);
    assert!(p.is_empty());
    let session = h.message_info >> 16;
    assert_ne!(session, 0);
    assert_eq!(h.message_info & 0xFFFF, 2);
    assert_eq!(h.service_info, 0x1001_0001);
    // A request with another session id: INVALID_SESSION.
    send(&mut socket, session + 1, 3, 0x10003, Vec::new()).await;
    let (h, p) = receive(&mut socket).await;
    assert_eq!(sub_code(&h, &p), 12);
    // Unknown function: UNSUPPORTED_METHOD (5).
    send(&mut socket, session, 4, 0x20FFF, Vec::new()).await;
    let (h, p) = receive(&mut socket).await;
    assert_eq!(sub_code(&h, &p), 5);
    // Undecodable payload: PAYLOAD_DECODING_ERR (13).
    send(&mut socket, session, 5, 0x200EB, vec![0xFF, 0xFF, 0xFF]).await;
    let (h, p) = receive(&mut socket).await;
    assert_eq!(sub_code(&h, &p), 13);
    // Subscribing returns a handle.
    send(&mut socket, session, 6, 0x2006A, Vec::new()).await;
    let (h, p) = receive(&mut socket).await;
    assert_eq!(h.frame_info, 0x1300_0000);
    assert_ne!(
        NotificationHandle::decode(p.as_slice()).unwrap().identifier,
        0
    );
    // CloseSession answers, then the socket closes.
    send(&mut socket, session, 7, 0x10002, Vec::new()).await;
    let (h, _) = receive(&mut socket).await;
    assert_eq!(h.frame_info, 0x1300_0000);
    let mut rest = Vec::new();
    assert_eq!(socket.read_to_end(&mut rest).await.unwrap(), 0);
}

#[tokio::test(start_paused = true)]
async fn garbage_drops_the_connection_but_not_the_server() {
    let (addr, _shutdown) = start().await;
    let mut bad = TcpStream::connect(addr).await.unwrap();
    bad.write_all(b"GET / HTTP/1.1\r\n\r\n").await.unwrap();
    let mut rest = Vec::new();
    assert_eq!(bad.read_to_end(&mut rest).await.unwrap(), 0);
    let mut good = TcpStream::connect(addr).await.unwrap();
    send(&mut good, 0, 1, 0x10001, login()).await;
    let (h, _) = receive(&mut good).await;
    assert_eq!(h.frame_info, 0x1300_0000);
}

#[tokio::test(start_paused = true)]
async fn silent_session_is_closed_after_its_timeout() {
    let (addr, _shutdown) = start().await;
    let mut socket = TcpStream::connect(addr).await.unwrap();
    let info = CreateSessionInfo {
        username: "admin".to_owned(),
        session_inactivity_timeout: 500,
        password: "admin".to_owned(),
        connection_inactivity_timeout: 100,
    };
    send(&mut socket, 0, 1, 0x10001, info.encode_to_vec()).await;
    receive(&mut socket).await;
    let opened = tokio::time::Instant::now();
    let mut rest = Vec::new();
    assert_eq!(socket.read_to_end(&mut rest).await.unwrap(), 0);
    // Virtual time: closed exactly when the session timeout ran out.
    assert_eq!(
        tokio::time::Instant::now() - opened,
        tokio::time::Duration::from_millis(500)
    );
}
