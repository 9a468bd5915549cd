//! The README's grpcurl walkthrough, run verbatim (only the port changes) with the real grpcurl
//! 1.8.6, which speaks only reflection v1alpha.

mod support;

use support::TestServer;

/// The `grpcurl` lines of the README's walkthrough, in order.
fn readme_grpcurl_commands() -> Vec<String> {
    let readme = include_str!("../README.md");
    readme
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("grpcurl "))
        .map(str::to_owned)
        .collect()
}

/// Splits a shell command line: words, with single-quoted strings kept whole.
fn shell_words(line: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut word = String::new();
    let mut quoted = false;
    let mut in_word = false;
    for c in line.chars() {
        match c {
            '\'' => {
                quoted = !quoted;
                in_word = true;
            }
            ' ' if !quoted => {
                if in_word {
                    words.push(std::mem::take(&mut word));
                    in_word = false;
                }
            }
            _ => {
                word.push(c);
                in_word = true;
            }
        }
    }
    if in_word {
        words.push(word);
    }
    words
}

#[tokio::test]
async fn readme_walkthrough_works_with_real_grpcurl() {
    let venv = tokio::task::spawn_blocking(support::py_tools)
        .await
        .unwrap();
    let grpcurl = venv.join("bin/grpcurl");
    let version = std::process::Command::new(&grpcurl)
        .arg("-version")
        .output()
        .unwrap();
    let version = String::from_utf8_lossy(&version.stdout).to_string()
        + &String::from_utf8_lossy(&version.stderr);
    assert!(version.contains("1.8.6"), "{version}");

    let server = TestServer::start().await;
    let commands = readme_grpcurl_commands();
    assert!(commands.len() >= 4, "README walkthrough has {commands:?}");
    let mut outputs = Vec::new();
    for line in &commands {
        let line = line.replace("127.0.0.1:50051", &server.addr.to_string());
        let words = shell_words(&line);
        let output = tokio::process::Command::new(&grpcurl)
            .args(&words[1..])
            .output()
            .await
            .unwrap();
        outputs.push((
            line,
            output.status.success(),
            String::from_utf8_lossy(&output.stdout).into_owned(),
            String::from_utf8_lossy(&output.stderr).into_owned(),
        ));
    }
    let find = |needle: &str| {
        outputs
            .iter()
            .find(|(line, ..)| line.contains(needle))
            .unwrap_or_else(|| panic!("no README command with {needle}"))
    };
    let (_, ok, out, err) = find(" list");
    assert!(*ok && out.contains("holoplan.v1.HoloPlan"), "{out}{err}");
    assert!(out.contains("grpc.health.v1.Health"), "{out}");
    let (_, ok, out, err) = find("describe");
    assert!(*ok && out.contains("rpc PlanCandidates"), "{out}{err}");
    assert!(out.contains("stream .holoplan.v1.ExecuteProgress"), "{out}");
    let (_, ok, out, err) = find("\"label\": \"demo\"");
    assert!(ok, "{err}");
    let json: serde_json::Value = serde_json::from_str(out).unwrap();
    assert_eq!(json["session"]["seed"], "42", "{out}");
    assert_eq!(json["session"]["label"], "demo");
    assert_eq!(json["session"]["state"], "SESSION_CREATED");
    // The walkthrough's bad request shows how an error names its field.
    let (_, ok, _, err) = find("motionThresholdM");
    assert!(!ok);
    assert!(err.contains("InvalidArgument"), "{err}");
    assert!(err.contains("motion_threshold_m: must be > 0"), "{err}");
}

#[test]
fn shell_words_keeps_quoted_json_whole() {
    assert_eq!(
        shell_words("grpcurl -d '{\"a\": 1}' host x/Y"),
        ["grpcurl", "-d", "{\"a\": 1}", "host", "x/Y"]
    );
}
