//! TLS end to end: a server with a certificate made at test time answers a real tonic client
//! that trusts it (HoloPlan and health), and refuses a plaintext client and one that does not
//! trust the certificate.

mod support;

use std::time::Duration;

use holoplan_proto::pb::holo_plan_client::HoloPlanClient;
use holoplan_server::config::TlsIdentity;
use support::{TestServer, TestSession, answer, within};
use tonic::transport::{Certificate, Channel, ClientTlsConfig};
use tonic_health::pb::{
    HealthCheckRequest, health_check_response::ServingStatus, health_client::HealthClient,
};

/// One generous bound for the whole test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(60);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_serves_a_trusting_client_and_refuses_plaintext() {
    within(BOUND, async {
        let made = rcgen::generate_simple_self_signed(vec!["localhost".to_owned()]).unwrap();
        let cert_pem = made.cert.pem();
        let identity = TlsIdentity {
            cert_pem: cert_pem.clone().into_bytes(),
            key_pem: made.key_pair.serialize_pem().into_bytes(),
        };
        let server = TestServer::start_with(|c| c.tls = Some(identity)).await;
        let https = format!("https://{}", server.addr);

        let trusting = ClientTlsConfig::new()
            .ca_certificate(Certificate::from_pem(&cert_pem))
            .domain_name("localhost");
        let channel = Channel::from_shared(https.clone())
            .unwrap()
            .tls_config(trusting)
            .unwrap()
            .connect()
            .await
            .expect("a client trusting the certificate connects over TLS");
        let mut client = HoloPlanClient::new(channel.clone());
        let session = TestSession::seeded(&mut client, 11).await;
        let info = session.info(&mut client).await;
        assert_eq!(info.session_id, session.id);
        assert_eq!(info.seed, 11);
        let health = answer(HealthClient::new(channel).check(HealthCheckRequest::default())).await;
        assert_eq!(health.status, ServingStatus::Serving as i32);

        // Plaintext HTTP/2 to the TLS port: the handshake is not TLS, so no call gets through.
        let plaintext = async {
            let channel = Channel::from_shared(server.url())
                .unwrap()
                .connect()
                .await?;
            HoloPlanClient::new(channel)
                .get_session(session.get())
                .await
                .map_err(|s| Box::new(s) as Box<dyn std::error::Error>)?;
            Ok::<_, Box<dyn std::error::Error>>(())
        };
        assert!(plaintext.await.is_err(), "a plaintext client was served");

        // A client that does not trust the certificate fails the handshake.
        let distrusting = ClientTlsConfig::new()
            .ca_certificate(Certificate::from_pem(
                rcgen::generate_simple_self_signed(vec!["localhost".to_owned()])
                    .unwrap()
                    .cert
                    .pem(),
            ))
            .domain_name("localhost");
        let refused = Channel::from_shared(https)
            .unwrap()
            .tls_config(distrusting)
            .unwrap()
            .connect()
            .await;
        assert!(refused.is_err(), "an untrusted certificate was accepted");

        // The server kept serving its trusting client through both refusals.
        let again = client.get_session(session.get()).await;
        assert!(again.is_ok(), "{again:?}");
        server.shutdown().await;
    })
    .await;
}
