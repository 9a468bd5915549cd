//! A cell with a Kortex arm: the project's Kortex-protocol simulator on a loopback port, in real
//! time ([`ServedSim`]), and a test server driving it over TCP (`--robot
//! kortex://127.0.0.1:PORT`, [`KortexCell`]).

use std::net::SocketAddr;
use std::time::Duration;

use holoplan_kortex::{KortexSim, KortexSimConfig, SimServerError};
use holoplan_proto::pb;
use holoplan_server::RobotSpec;
use tokio::sync::oneshot;

use super::{Client, TestServer};

/// A Kortex-protocol simulator serving a listener until [`ServedSim::stop`] (or the drop of
/// the value, which ends it the same way).
pub struct ServedSim {
    /// The simulator (its fault controls: `drop_connections`, ...).
    pub sim: KortexSim,
    /// Where it listens.
    pub addr: SocketAddr,
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<(), SimServerError>>,
}

impl ServedSim {
    /// Serves `sim` on `listener`.
    pub fn serve(sim: KortexSim, listener: tokio::net::TcpListener) -> Self {
        let addr = listener.local_addr().unwrap();
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn({
            let sim = sim.clone();
            async move {
                sim.serve(listener, async move {
                    let _ = stopped.await;
                })
                .await
            }
        });
        Self {
            sim,
            addr,
            stop,
            task,
        }
    }

    /// A simulator of `config` serving a port-0 loopback listener.
    pub async fn start(config: KortexSimConfig) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        Self::serve(KortexSim::new(config).unwrap(), listener)
    }

    /// Stops serving; how the serve loop ended.
    pub async fn stop(self) -> Result<(), SimServerError> {
        let _ = self.stop.send(());
        self.task.await.expect("the simulator's task did not panic")
    }
}

/// The simulator and the server that drives it.
pub struct KortexCell {
    /// The simulator (its fault controls: `drop_connections`, ...).
    pub sim: KortexSim,
    /// The server.
    pub server: TestServer,
    served: Option<ServedSim>,
}

impl KortexCell {
    /// Starts a simulator with `config` and a server connected to it (waits for the
    /// connection).
    pub async fn start(config: KortexSimConfig) -> Self {
        Self::start_with(config, |_| {}).await
    }

    /// [`KortexCell::start`] with the server's config adjusted by `adjust` (the robot is the
    /// simulator whatever it does).
    pub async fn start_with(
        config: KortexSimConfig,
        adjust: impl FnOnce(&mut holoplan_server::config::Config),
    ) -> Self {
        let served = ServedSim::start(config).await;
        let port = served.addr.port();
        let server = TestServer::start_with(|c| {
            adjust(c);
            c.robot = RobotSpec::Kortex {
                host: "127.0.0.1".into(),
                port,
            };
        })
        .await;
        until_connected(&mut server.client().await).await;
        Self {
            sim: served.sim.clone(),
            server,
            served: Some(served),
        }
    }

    /// Stops the server, then the simulator.
    pub async fn shutdown(mut self) {
        self.server.shutdown().await;
        if let Some(served) = self.served.take() {
            let _ = served.stop().await;
        }
    }
}

/// Waits (at most 30 s) until GetRobotState says the robot is connected; that state.
pub async fn until_connected(client: &mut Client) -> pb::RobotState {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        let state = super::robot_state(client).await;
        if state.connection == pb::ConnectionState::Connected as i32 {
            return state;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the robot never connected: {state:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
