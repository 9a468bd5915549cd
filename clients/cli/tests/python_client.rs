//! End to end: the Python client (clients/python) against the real server. The stubs are
//! generated from proto/ with the venv's grpcio-tools into a temporary directory, then
//! `clients/python/tests/test_client.py` runs as a plain script and must report all passed.

mod support;

use std::process::Command;

use support::{TestServer, py_tools, repo_root};

#[test]
fn python_client_tests_pass_against_the_server() {
    let venv = py_tools();
    let python = venv.join("bin/python");
    let root = repo_root();
    let gen_dir = tempfile::tempdir().unwrap();

    let protos: Vec<_> = std::fs::read_dir(root.join("proto/holoplan/v1"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "proto"))
        .collect();
    assert!(protos.len() >= 10, "{protos:?}");
    let out = Command::new(&python)
        .args(["-m", "grpc_tools.protoc", "-I"])
        .arg(root.join("proto"))
        .arg(format!("--python_out={}", gen_dir.path().display()))
        .arg(format!("--grpc_python_out={}", gen_dir.path().display()))
        .args(&protos)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "protoc: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        gen_dir
            .path()
            .join("holoplan/v1/holoplan_pb2_grpc.py")
            .exists()
    );

    let server = TestServer::start();
    let out = Command::new(&python)
        .arg(root.join("clients/python/tests/test_client.py"))
        .env("HOLOPLAN_SERVER", server.url())
        .env("HOLOPLAN_CLIENT_GEN", gen_dir.path())
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "test_client.py failed:\n{stdout}\n{stderr}"
    );
    let summary = stdout.lines().last().unwrap_or_default();
    let (passed, failed) = summary
        .split_once(" passed, ")
        .and_then(|(p, f)| {
            Some((
                p.parse::<u32>().ok()?,
                f.strip_suffix(" failed")?.parse::<u32>().ok()?,
            ))
        })
        .unwrap_or_else(|| panic!("no summary line: {stdout}"));
    assert_eq!(failed, 0, "{stdout}\n{stderr}");
    assert!(passed >= 7, "{stdout}");
}
