//! Compiles the Foxglove schema subset (shipped, the schema data of the Foxglove channels) and the
//! test-only stand-in API with protox: no `protoc` needed. Each becomes an encoded, self-contained
//! FileDescriptorSet (imports such as google/protobuf/timestamp.proto included) plus prost code.

use prost::Message;
use std::{env, fs, path::PathBuf};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out_dir = PathBuf::from(env::var("OUT_DIR")?);

    let foxglove = protox::compile(
        [
            "proto/foxglove/SceneUpdate.proto",
            "proto/foxglove/FrameTransform.proto",
        ],
        ["proto"],
    )?;
    fs::write(
        out_dir.join("foxglove_descriptor.bin"),
        foxglove.encode_to_vec(),
    )?;
    tonic_prost_build::configure()
        .build_server(false)
        .build_client(false)
        .out_dir(&out_dir)
        .compile_fds(foxglove)?;

    let test_out = out_dir.join("test_api");
    fs::create_dir_all(&test_out)?;
    let test_api = protox::compile(["proto/test/holoplan_test.proto"], ["proto"])?;
    fs::write(test_out.join("descriptor.bin"), test_api.encode_to_vec())?;
    tonic_prost_build::configure()
        .build_server(false)
        .build_client(false)
        .btree_map(".")
        .out_dir(&test_out)
        .compile_fds(test_api)?;

    println!("cargo:rerun-if-changed=proto");
    Ok(())
}
