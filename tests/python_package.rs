//! The Python client installs as a package (issue 18, point 5): `python -m build` makes an
//! sdist and, from that sdist alone, a wheel that carries the stubs generated from `proto/` (with
//! their `.pyi` type stubs); the wheel installs into a fresh virtualenv with nothing but its
//! run-time dependencies (no grpcio-tools), and `examples/full_flow.py`, copied into a
//! temporary directory, runs the whole session flow with it against a real `holoplan serve`.
//!
//! How it stays cheap and offline: the builds run with `--no-isolation` in the py-tools venv,
//! which `.ci/py-tools` gives the package's pinned build requirements (setuptools,
//! grpcio-tools) and `build`. An isolated `python -m build` installs those from PyPI into two
//! throw-away environments (one for the sdist, one for the wheel) on every run: about 16 s
//! and the network each time, against a few seconds here. The fresh venv installs the wheel
//! with `--no-index` from the wheels `.ci/py-tools` downloaded (grpcio, protobuf and what they
//! need), so a wheel that needed anything more at run time fails to install.
//!
//! The builds work on a copy of `clients/python` and `proto/holoplan` in a temporary tree laid
//! out like the repository: setuptools writes `build/` and `*.egg-info` beside `setup.py`, so
//! the checkout stays untouched, and the copy shows the build needs nothing else of it.

mod support;

use std::{
    collections::BTreeSet,
    path::{Path, PathBuf},
    process::{Command, Output},
};

use support::process::ServeProcess;

/// Copies the directory `from` to `to`, leaving out build products and generated stubs.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let name = entry.file_name();
        let name_str = name.to_string_lossy();
        if ["gen", "build", "dist", "__pycache__"].contains(&name_str.as_ref())
            || name_str.ends_with(".egg-info")
            || name_str.ends_with(".pyc")
        {
            continue;
        }
        let target = to.join(&name);
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

/// A Python command with none of the caller's Python environment: no PYTHONPATH, no user
/// site-packages, no stub directory override.
fn python(program: &Path) -> Command {
    let mut command = Command::new(program);
    command
        .env_remove("PYTHONPATH")
        .env_remove("PYTHONHOME")
        .env_remove("HOLOPLAN_CLIENT_GEN")
        .env_remove("VIRTUAL_ENV")
        .env("PYTHONNOUSERSITE", "1")
        .env("PYTHONDONTWRITEBYTECODE", "1");
    command
}

/// Runs `command`; its output, or a panic naming `what` with both streams.
fn run(what: &str, command: &mut Command) -> Output {
    let out = command.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Lists an sdist, a wheel and the wheel's `Requires-Dist`, one `kind value` line each.
const LIST: &str = r#"
import sys, tarfile, zipfile
kind, path = sys.argv[1], sys.argv[2]
if kind == "sdist":
    with tarfile.open(path) as t:
        for name in t.getnames():
            print("file", name)
else:
    with zipfile.ZipFile(path) as z:
        for name in z.namelist():
            print("file", name)
            if name.endswith(".dist-info/METADATA"):
                for line in z.read(name).decode().splitlines():
                    if line.startswith("Requires-Dist:"):
                        print("requires", line.split(":", 1)[1].strip())
"#;

/// What [`LIST`] prints of `path`: the file names and the requirements.
fn list(python_bin: &Path, kind: &str, path: &Path) -> (BTreeSet<String>, Vec<String>) {
    let out = run(
        &format!("listing {}", path.display()),
        python(python_bin).args(["-c", LIST, kind]).arg(path),
    );
    let (mut files, mut requires) = (BTreeSet::new(), Vec::new());
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        match line.split_once(' ') {
            Some(("file", name)) => {
                files.insert(name.to_owned());
            }
            Some(("requires", req)) => requires.push(req.to_owned()),
            _ => panic!("unexpected listing line {line:?}"),
        }
    }
    (files, requires)
}

/// The one file in `dir` whose name ends with `suffix`.
fn only(dir: &Path, suffix: &str) -> PathBuf {
    let found: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(suffix))
        .collect();
    assert_eq!(found.len(), 1, "{suffix} in {}: {found:?}", dir.display());
    found[0].clone()
}

#[test]
fn the_wheel_installs_into_a_fresh_venv_and_runs_the_full_flow() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tools = support::py_tools();
    let tools_python = tools.join("bin/python");
    let work = tempfile::tempdir().unwrap();

    // The proto files the stubs come from: each must reach the sdist and the wheel.
    let mut protos: Vec<String> = std::fs::read_dir(root.join("proto/holoplan/v1"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter_map(|n| n.strip_suffix(".proto").map(str::to_owned))
        .collect();
    protos.sort();
    assert!(protos.len() >= 10, "{protos:?}");

    // A tree like the repository's, with only what the package builds from.
    let tree = work.path().join("repo");
    copy_tree(&root.join("clients/python"), &tree.join("clients/python"));
    copy_tree(&root.join("proto/holoplan"), &tree.join("proto/holoplan"));
    let package = tree.join("clients/python");

    // `python -m build`: the sdist, then the wheel built from the unpacked sdist.
    let dist = work.path().join("dist");
    run(
        "python -m build",
        python(&tools_python)
            .args(["-m", "build", "--no-isolation", "--outdir"])
            .arg(&dist)
            .arg(&package),
    );
    let sdist = only(&dist, ".tar.gz");
    let wheel = only(&dist, ".whl");
    let (sdist_files, _) = list(&tools_python, "sdist", &sdist);
    let (wheel_files, requires) = list(&tools_python, "wheel", &wheel);
    let top = sdist_files
        .iter()
        .find_map(|f| f.strip_suffix("/setup.py"))
        .unwrap_or_else(|| panic!("no setup.py in the sdist: {sdist_files:#?}"))
        .to_owned();
    for name in &protos {
        let proto = format!("{top}/proto/holoplan/v1/{name}.proto");
        assert!(sdist_files.contains(&proto), "{proto}: {sdist_files:#?}");
        for generated in ["_pb2.py", "_pb2.pyi", "_pb2_grpc.py"] {
            let file = format!("holoplan_client/gen/holoplan/v1/{name}{generated}");
            assert!(wheel_files.contains(&file), "{file}: {wheel_files:#?}");
        }
    }
    assert!(
        wheel_files.contains("holoplan_client/py.typed"),
        "{wheel_files:#?}"
    );
    // What an install pulls in: the requirements outside extras (`[generate]` asks for
    // grpcio-tools, to regenerate the stubs from a checkout).
    let names: Vec<String> = requires
        .iter()
        .filter(|r| !r.contains("extra =="))
        .map(|r| {
            r.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '_'))
                .next()
                .unwrap_or_default()
                .to_ascii_lowercase()
        })
        .collect();
    assert_eq!(names, ["grpcio", "protobuf"], "Requires-Dist: {requires:?}");

    // `pip install ./clients/python` builds a wheel from the source tree itself (protos from
    // ../../proto, not an sdist's copy): it carries the same files.
    let direct = work.path().join("direct");
    run(
        "python -m build --wheel",
        python(&tools_python)
            .args(["-m", "build", "--wheel", "--no-isolation", "--outdir"])
            .arg(&direct)
            .arg(&package),
    );
    let (direct_files, _) = list(&tools_python, "wheel", &only(&direct, ".whl"));
    assert_eq!(direct_files, wheel_files);

    // A fresh venv, the wheel installed offline with its run-time dependencies only.
    let venv = work.path().join("venv");
    run(
        "python -m venv",
        python(&tools_python).args(["-m", "venv"]).arg(&venv),
    );
    let venv_python = venv.join("bin/python");
    run(
        "pip install the wheel",
        python(&venv_python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "--no-index",
                "--find-links",
            ])
            .arg(tools.join("wheels"))
            .arg(&wheel),
    );

    // Outside the repository: the example alone in a temporary directory.
    let run_dir = work.path().join("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    let example = run_dir.join("full_flow.py");
    std::fs::copy(root.join("clients/python/examples/full_flow.py"), &example).unwrap();

    let out = run(
        "importing the installed client",
        python(&venv_python).current_dir(&run_dir).args([
            "-c",
            "import importlib.util, holoplan_client\n\
             print(holoplan_client.__file__)\n\
             print(importlib.util.find_spec('grpc_tools') is None)",
        ]),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let mut lines = stdout.lines();
    let module = PathBuf::from(lines.next().unwrap_or_default());
    assert!(
        module.starts_with(&venv) && module.to_string_lossy().contains("site-packages"),
        "holoplan_client came from {}",
        module.display()
    );
    assert_eq!(lines.next(), Some("True"), "grpcio-tools is installed");

    let server = ServeProcess::start();
    tokio::runtime::Runtime::new()
        .unwrap()
        .block_on(server.client());
    let out = run(
        "full_flow.py",
        python(&venv_python)
            .current_dir(&run_dir)
            .arg(&example)
            .args(["--server", &server.addr.to_string()]),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("executed the move to the pick pose: EXECUTION_DONE"),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("executed candidate ") && l.ends_with(": EXECUTION_DONE")),
        "{stdout}"
    );
    assert!(stdout.contains("session closed"), "{stdout}");
    assert_eq!(stdout.lines().last(), Some("full flow done"), "{stdout}");
    // And this server ran it: its one recording holds both executions, ended DONE.
    let summary = support::process::inspect(&server.recording());
    assert!(summary.contains("Execute: 2 calls (2 ok"), "{summary}");
    assert!(summary.contains("status: EXECUTION_DONE"), "{summary}");
}
