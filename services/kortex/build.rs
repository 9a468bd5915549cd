//! Compiles the Kortex message subset in `proto/kinova/` with the pure-Rust protox compiler
//! (no `protoc` needed). Messages only: the gateway frames RPCs itself.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = [
        "proto/kinova/errors.proto",
        "proto/kinova/frame.proto",
        "proto/kinova/common.proto",
        "proto/kinova/session.proto",
        "proto/kinova/base.proto",
        "proto/kinova/base_cyclic.proto",
    ];
    let fds = protox::compile(files, ["proto"])?;
    tonic_prost_build::configure()
        .build_server(false)
        .build_client(false)
        .build_transport(false)
        .include_file("kortex_pb.rs")
        .compile_fds(fds)?;
    println!("cargo:rerun-if-changed=proto");
    Ok(())
}
