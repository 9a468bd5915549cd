//! The tools that the `.ci/` scripts install under `target/` for the tests (the Python venv,
//! the browser), made ready on first use under a file lock, so that test binaries running in
//! parallel install them once. It depends on std alone, so the CLI's tests include this file
//! by path.

use std::path::{Path, PathBuf};

/// Runs `.ci/<script>` of the repository at `repo_root`, which installs into the folder that
/// `env_var` names (when unset, `target/<script>`): that folder, or why it is not ready.
pub fn ready(repo_root: &Path, script: &str, env_var: &str) -> Result<PathBuf, String> {
    let folder = std::env::var_os(env_var)
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root.join("target").join(script));
    std::fs::create_dir_all(repo_root.join("target")).map_err(|e| e.to_string())?;
    let lock_path = repo_root.join(format!("target/{script}.lock"));
    let lock =
        std::fs::File::create(&lock_path).map_err(|e| format!("{}: {e}", lock_path.display()))?;
    lock.lock()
        .map_err(|e| format!("{}: {e}", lock_path.display()))?;
    let output = std::process::Command::new("bash")
        .arg(repo_root.join(".ci").join(script))
        .env(env_var, &folder)
        .output()
        .map_err(|e| format!("bash .ci/{script}: {e}"))?;
    if !output.status.success() {
        return Err(format!(
            ".ci/{script} failed ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr)
        ));
    }
    Ok(folder)
}
