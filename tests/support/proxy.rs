//! A loopback TCP proxy whose link a test can break the ways networks break: stall it
//! (nothing moves either way, nothing is closed: a SIGSTOPped peer, a dead Wi-Fi, a half-open
//! connection TCP has not noticed), cut it (every connection closed, new ones refused: a
//! pulled cable), and restore it.
//!
//! Contract: [`LinkProxy::start`] forwards every connection accepted on its own port to the
//! target, byte for byte, while [`LinkMode::Forward`]. [`LinkMode::Stalled`] holds every byte
//! (buffered ones are delivered on restore) and keeps every socket open; new connections are
//! accepted but stall too. [`LinkMode::Cut`] closes every proxied connection at once, and
//! closes new ones as soon as they are accepted, until the mode changes.
#![allow(dead_code, unreachable_pub)]

use std::net::SocketAddr;

use tokio::{
    io::{AsyncReadExt, AsyncWriteExt},
    net::{TcpListener, TcpStream, tcp},
    sync::watch,
};

/// What the proxy does with the bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkMode {
    /// Forward them.
    Forward,
    /// Hold them, and the connections open.
    Stalled,
    /// Close every connection, and refuse new ones.
    Cut,
}

/// A running proxy; it stops accepting when dropped (proxied connections then close).
pub struct LinkProxy {
    /// The proxy's own address: connect here instead of the target.
    pub addr: SocketAddr,
    mode: watch::Sender<LinkMode>,
    task: tokio::task::JoinHandle<()>,
}

impl LinkProxy {
    /// A proxy to `target`, forwarding.
    pub async fn start(target: SocketAddr) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (mode, watching) = watch::channel(LinkMode::Forward);
        let task = tokio::spawn(async move {
            while let Ok((client, _)) = listener.accept().await {
                if *watching.borrow() == LinkMode::Cut {
                    continue;
                }
                let Ok(server) = TcpStream::connect(target).await else {
                    continue;
                };
                let _ = (client.set_nodelay(true), server.set_nodelay(true));
                let (client_read, client_write) = client.into_split();
                let (server_read, server_write) = server.into_split();
                tokio::spawn(pump(client_read, server_write, watching.clone()));
                tokio::spawn(pump(server_read, client_write, watching.clone()));
            }
        });
        Self { addr, mode, task }
    }

    /// Switches the link to `mode`.
    pub fn set(&self, mode: LinkMode) {
        self.mode.send_replace(mode);
    }

    /// The mode now.
    pub fn mode(&self) -> LinkMode {
        *self.mode.borrow()
    }
}

impl Drop for LinkProxy {
    fn drop(&mut self) {
        self.task.abort();
        // Closes every proxied connection too.
        self.mode.send_replace(LinkMode::Cut);
    }
}

/// Copies `from` to `to` until either closes or the link is cut; while stalled, moves nothing
/// and keeps both halves open.
async fn pump(
    mut from: tcp::OwnedReadHalf,
    mut to: tcp::OwnedWriteHalf,
    mut mode: watch::Receiver<LinkMode>,
) {
    let mut buffer = vec![0u8; 16 * 1024];
    loop {
        let now = *mode.borrow_and_update();
        match now {
            LinkMode::Cut => return,
            LinkMode::Stalled => {
                if mode.changed().await.is_err() {
                    return;
                }
                continue;
            }
            LinkMode::Forward => {}
        }
        let n = tokio::select! {
            read = from.read(&mut buffer) => match read {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            },
            changed = mode.changed() => {
                if changed.is_err() {
                    return;
                }
                continue;
            }
        };
        // Read while forwarding; hold it if the link stalled meanwhile, drop it if cut.
        loop {
            let now = *mode.borrow_and_update();
            match now {
                LinkMode::Cut => return,
                LinkMode::Forward => break,
                LinkMode::Stalled => {
                    if mode.changed().await.is_err() {
                        return;
                    }
                }
            }
        }
        if to.write_all(&buffer[..n]).await.is_err() {
            return;
        }
    }
}
