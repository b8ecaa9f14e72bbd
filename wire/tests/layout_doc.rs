//! `docs/wire.md` is the layout other languages check against: it must be what the code says.

#[test]
fn docs_wire_md_matches_the_code() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/wire.md");
    let want = microgrip_wire::layout::markdown();
    let have = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        have == want,
        "docs/wire.md is out of date: run `cargo run -p microgrip-wire --example wire_doc > docs/wire.md`"
    );
}

#[test]
fn every_record_field_is_listed_without_overlap_or_gap() {
    for r in microgrip_wire::layout::all() {
        let mut at = 0;
        for f in r.fields {
            assert_eq!(
                f.offset, at,
                "{}.{} starts at {}",
                r.rust_name, f.name, f.offset
            );
            assert_eq!(
                f.offset % f.size.clamp(1, 8),
                0,
                "{}.{} misaligned",
                r.rust_name,
                f.name
            );
            at += f.size;
        }
        assert_eq!(at, r.size, "{} ends at {at}", r.rust_name);
        assert!(r.type_name.starts_with("microgrip::"));
    }
}

#[test]
fn records_round_trip_through_their_bytes() {
    use microgrip_wire::{Command, CommandKind, Reply, State, TelemetryBatch};
    let mut s = State::default();
    s.sample.tick = 42;
    s.sample.left.command_v = -12.5;
    s.published_ns = u64::MAX;
    assert_eq!(State::from_bytes(s.as_bytes()), Some(s));
    // The bytes carry each field where the published layout puts it (the table docs/wire.md
    // is made from, against the struct's real memory).
    let layout = microgrip_wire::layout::all()
        .into_iter()
        .find(|r| r.rust_name == "State")
        .unwrap();
    let at = |name: &str| {
        let f = layout.fields.iter().find(|f| f.name == name).unwrap();
        &s.as_bytes()[f.offset..f.offset + f.size]
    };
    assert_eq!(at("published_ns"), &u64::MAX.to_ne_bytes());
    let sample = layout
        .fields
        .iter()
        .find(|f| f.name == "sample")
        .unwrap()
        .offset;
    assert_eq!(
        &s.as_bytes()[sample..sample + 8],
        &42u64.to_ne_bytes(),
        "sample.tick"
    );
    // Any other length is refused, not read past or short.
    let n = s.as_bytes().len();
    assert_eq!(State::from_bytes(&s.as_bytes()[..n - 1]), None);
    assert_eq!(Reply::from_bytes(&[0u8; 25]), None);
    let c = Command {
        id: 9,
        kind: CommandKind::Stop.code(),
        ..Command::default()
    };
    assert_eq!(Command::from_bytes(c.as_bytes()), Some(c));
    // Field offsets are where docs/wire.md says: the id is the first 8 bytes.
    assert_eq!(&c.as_bytes()[..8], &9u64.to_ne_bytes());
    let b = TelemetryBatch::from_bytes(&vec![0xffu8; 11280]).unwrap();
    // A garbage count never reads past the batch.
    assert_eq!(b.samples().len(), microgrip_wire::TELEMETRY_BATCH);
}
