//! Prints `docs/wire.md`: `cargo run -p microgrip-wire --example wire_doc > docs/wire.md`.
fn main() {
    print!("{}", microgrip_wire::layout::markdown());
}
