//! Writes the binary seed corpora of the fuzz targets `command` and `wire` (fuzz/README.md):
//! `cargo run -p microgrip-wire --example fuzz_seeds -- fuzz/seeds`.

use microgrip_wire::{
    Command, CommandKind, Fault, FaultCode, Mode, Reason, Reply, Shaping, State, TelemetryBatch,
};
use std::path::Path;

fn write(dir: &Path, name: &str, bytes: &[u8]) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join(name), bytes).unwrap();
}

fn main() {
    let root = std::env::args().nth(1).expect("usage: fuzz_seeds DIR");
    let root = Path::new(&root);
    let cmd = |kind: CommandKind| Command {
        id: 1,
        kind: kind.code(),
        ..Command::default()
    };
    let commands = [
        (
            "open-95",
            Command {
                opening_um: 95.0,
                ..cmd(CommandKind::SetOpening)
            },
        ),
        (
            "open-95-slow-shaped",
            Command {
                opening_um: 95.0,
                speed_um_s: 100.0,
                shaping: Shaping::On.code(),
                ..cmd(CommandKind::SetOpening)
            },
        ),
        (
            "deflect-edges",
            Command {
                left_um: 6.0,
                right_um: -6.0,
                ..cmd(CommandKind::SetDeflections)
            },
        ),
        (
            "deflect-nan",
            Command {
                left_um: f64::NAN,
                ..cmd(CommandKind::SetDeflections)
            },
        ),
        (
            "mode-rst",
            Command {
                mode: Mode::Rst.code(),
                ..cmd(CommandKind::SetMode)
            },
        ),
        ("stop", cmd(CommandKind::Stop)),
        ("clear-fault", cmd(CommandKind::ClearFault)),
    ];
    for (name, c) in commands {
        write(&root.join("command"), name, c.as_bytes());
    }
    let mut s = State::default();
    s.sample.tick = 123_456;
    s.sample.mode = Mode::HacLac.code();
    s.sample.set_fault(Some(
        Fault::new(FaultCode::IoRead, Some(microgrip_wire::Arm::Left)).with_detail(19),
    ));
    s.wire_version = microgrip_wire::WIRE_VERSION;
    write(&root.join("wire"), "state-faulted", s.as_bytes());
    write(
        &root.join("wire"),
        "reply-rejected",
        Reply::rejected(3, Reason::OutOfRange).as_bytes(),
    );
    let mut b = TelemetryBatch {
        seq: 7,
        count: 64,
        ..TelemetryBatch::default()
    };
    b.samples[63].tick = 99;
    write(&root.join("wire"), "batch-full", b.as_bytes());
}
