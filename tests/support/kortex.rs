//! A cell with a Kortex arm: the project's Kortex-protocol simulator on a loopback port, in real
//! time, and a test server driving it over TCP (`--robot kortex://127.0.0.1:PORT`).

use std::time::Duration;

use holoplan_kortex::{KortexSim, KortexSimConfig};
use holoplan_proto::pb;
use holoplan_server::RobotSpec;
use tokio::sync::oneshot;

use super::{Client, TestServer};

/// The simulator and the server that drives it.
pub struct KortexCell {
    /// The simulator (its fault controls: `drop_connections`, ...).
    pub sim: KortexSim,
    /// The server.
    pub server: TestServer,
    sim_stop: Option<oneshot::Sender<()>>,
    sim_task: Option<tokio::task::JoinHandle<()>>,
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
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = listener.local_addr().unwrap().port();
        let sim = KortexSim::new(config).unwrap();
        let (sim_stop, stopped) = oneshot::channel::<()>();
        let sim_task = tokio::spawn({
            let sim = sim.clone();
            async move {
                let _ = sim
                    .serve(listener, async move {
                        let _ = stopped.await;
                    })
                    .await;
            }
        });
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
            sim,
            server,
            sim_stop: Some(sim_stop),
            sim_task: Some(sim_task),
        }
    }

    /// Stops the server, then the simulator.
    pub async fn shutdown(mut self) {
        self.server.shutdown().await;
        if let Some(stop) = self.sim_stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.sim_task.take() {
            let _ = task.await;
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
