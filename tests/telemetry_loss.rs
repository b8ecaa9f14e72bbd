//! A consumer that stalls longer than its buffer (`TELEMETRY_BUFFER` batches of 64 ticks,
//! 0.82 s at 20 kHz) loses the oldest batches, and the loss is never silent: the
//! subscriber counts every batch number that did not arrive, and what it hands out after the
//! stall is contiguous again (issue #21).

mod common;

use common::Daemon;
use microgrip_client::TELEMETRY_BUFFER;
use std::time::{Duration, Instant};

#[test]
fn a_stalled_consumer_loses_the_oldest_batches_and_counts_them() {
    let d = Daemon::start("tloss");
    let g = d.client();
    let sub = g.telemetry().unwrap();
    // Keep up for a moment: nothing lost.
    let t = Instant::now();
    let mut received = 0u64;
    let mut first_seq = None;
    let mut last_seq = 0;
    while t.elapsed() < Duration::from_millis(300) {
        while let Some(b) = sub.receive().unwrap() {
            first_seq.get_or_insert(b.seq);
            last_seq = b.seq;
            received += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(received > 10, "{received} batches");
    assert_eq!(
        sub.lost_batches(),
        0,
        "a consumer that keeps up lost batches"
    );
    // Stall for twice the buffer's span, then drain.
    let span_s = TELEMETRY_BUFFER as f64 * 64.0 / 20_000.0;
    std::thread::sleep(Duration::from_secs_f64(2.0 * span_s));
    let mut after = Vec::new();
    let drain_start = Instant::now();
    while let Some(b) = sub.receive().unwrap() {
        after.push(b.seq);
    }
    // The daemon keeps publishing while we drain (one batch per 3.2 ms, and on two cores the
    // control thread can preempt the drain), so the drain may also see batches that arrived
    // after the stall ended.
    let batch_period_s = 64.0 / 20_000.0;
    let arrived_while_draining =
        (drain_start.elapsed().as_secs_f64() / batch_period_s).ceil() as usize + 1;
    let lost = sub.lost_batches();
    eprintln!(
        "a {:.2} s stall: {} batches kept of a {TELEMETRY_BUFFER}-batch buffer ({arrived_while_draining} may have arrived while draining), {lost} lost",
        2.0 * span_s,
        after.len()
    );
    assert!(lost > 0, "a stall of twice the buffer lost nothing?");
    // The count is exact: every number from the first batch to the last is either received
    // or counted lost.
    received += after.len() as u64;
    let last = *after.last().unwrap();
    assert_eq!(received + lost, last - first_seq.unwrap() + 1);
    // What survived is the newest, contiguous, and at most a buffer's worth (plus what
    // arrived during the drain).
    assert!(after.windows(2).all(|w| w[1] == w[0] + 1), "{after:?}");
    assert!(
        after.len() <= TELEMETRY_BUFFER + arrived_while_draining,
        "{} kept, {arrived_while_draining} could have arrived while draining",
        after.len()
    );
    assert!(
        after[0] > last_seq + 1,
        "the oldest were kept, not the newest"
    );
}
