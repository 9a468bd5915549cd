//! Compiles `holoplan/v1/*.proto` with the pure-Rust protox (no system protoc), keeps the encoded
//! FileDescriptorSet for reflection and MCAP schemas, and generates the tonic/prost code.

use prost::Message;
use std::{env, fs, path::PathBuf};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env::var("CARGO_MANIFEST_DIR")?);
    let dir = root.join("holoplan/v1");
    // Every file of the package, sorted, so the descriptor's bytes do not depend on directory order.
    let mut files: Vec<String> = fs::read_dir(&dir)?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".proto"))
        .map(|n| format!("holoplan/v1/{n}"))
        .collect();
    files.sort();
    let fds = protox::compile(&files, [root.as_path()])?;

    let out_dir = PathBuf::from(env::var("OUT_DIR")?);
    fs::write(out_dir.join("holoplan_descriptor.bin"), fds.encode_to_vec())?;
    // The .proto texts themselves, for clients that parse them at run time (the web console).
    let mut sources = String::from("&[\n");
    for file in &files {
        let path = root.join(file);
        sources.push_str(&format!(
            "    ({file:?}, include_str!({:?})),\n",
            path.display().to_string()
        ));
    }
    sources.push_str("]\n");
    fs::write(out_dir.join("proto_sources.rs"), sources)?;

    tonic_prost_build::configure()
        .build_server(true)
        .build_client(true)
        // Map fields encode in key order, so equal messages are equal bytes (replay compares bytes).
        .btree_map(".")
        .compile_fds(fds)?;

    println!("cargo:rerun-if-changed=holoplan");
    Ok(())
}
