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
