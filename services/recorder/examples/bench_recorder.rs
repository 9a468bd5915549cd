//! Recorder throughput and the cost on an RPC's path.
//!
//! `cargo run --release -p holoplan-recorder --example bench_recorder`
//!
//! Prints, per compression, the synchronous writer's throughput for 4 KiB records, and the mean
//! time a `RecorderHandle::record_call_response` call takes (the hand-over an RPC pays).
// Measuring, not results: wall-clock timing is the point of this binary.
#![allow(clippy::disallowed_types, clippy::disallowed_methods)]

use holoplan_recorder::{
    ChunkCompression, Recorder, RecorderOptions, SessionMetadata, SessionSchemas, SessionWriter,
    WriterOptions,
};
use std::io::Cursor;
use std::time::Instant;

const DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/test_api/descriptor.bin"));
const RECORDS: u32 = 20_000;
const RECORD_BYTES: usize = 4096;

fn metadata() -> SessionMetadata {
    SessionMetadata {
        server_version: "bench".into(),
        git_commit: String::new(),
        effective_config: "{}".into(),
        session_seed: 1,
        robot_model_digest: String::new(),
        session_id: "bench".into(),
        format_version: holoplan_recorder::FORMAT_VERSION,
    }
}

/// Compressible but not trivial payload (floats of a smooth path, as plans are).
fn payload(i: u32) -> Vec<u8> {
    (0..RECORD_BYTES / 8)
        .flat_map(|k| (f64::from(i) * 1e-3 + k as f64 * 1e-2).sin().to_le_bytes())
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let schemas = SessionSchemas::holoplan_v1(DESCRIPTOR_SET);
    let payloads: Vec<Vec<u8>> = (0..64).map(payload).collect();
    for (name, compression) in [
        ("none", ChunkCompression::None),
        ("zstd3", ChunkCompression::Zstd { level: 3 }),
        ("lz4", ChunkCompression::Lz4 { level: 0 }),
    ] {
        let options = WriterOptions {
            compression,
            ..WriterOptions::default()
        };
        let mut w = SessionWriter::new(Cursor::new(Vec::new()), &schemas, &metadata(), options)?;
        let start = Instant::now();
        for i in 0..RECORDS {
            let t = u64::from(i) * 1_000_000; // 1 ms apart on the logical clock
            w.record_call_response(t, i, "PlanCandidates", &payloads[i as usize % 64])?;
        }
        let bytes = w.finish()?.into_inner();
        let secs = start.elapsed().as_secs_f64();
        let mib = f64::from(RECORDS) * RECORD_BYTES as f64 / (1024.0 * 1024.0);
        println!(
            "writer {name}: {RECORDS} x {RECORD_BYTES} B in {:.1} ms = {:.0} MiB/s, file {:.1} MiB",
            secs * 1e3,
            mib / secs,
            bytes.len() as f64 / (1024.0 * 1024.0)
        );

        let recorder = Recorder::spawn(
            Cursor::new(Vec::new()),
            &schemas,
            &metadata(),
            RecorderOptions {
                writer: options,
                queue_capacity: RECORDS as usize,
                idle_flush: None,
            },
        )?;
        let h = recorder.handle();
        let mut worst_ns = 0u128;
        let start = Instant::now();
        for i in 0..RECORDS {
            let data = payloads[i as usize % 64].clone();
            let one = Instant::now();
            h.record_call_response(u64::from(i) * 1_000_000, i, "PlanCandidates", data)?;
            worst_ns = worst_ns.max(one.elapsed().as_nanos());
        }
        let send_ns = start.elapsed().as_nanos() as f64 / f64::from(RECORDS);
        recorder.finish()?;
        println!(
            "handle {name}: record_call_response mean {send_ns:.0} ns (incl. payload clone), worst {worst_ns} ns"
        );
    }
    Ok(())
}
