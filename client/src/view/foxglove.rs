//! The Foxglove WebSocket protocol (`foxglove.websocket.v1`, the spec of foxglove/ws-protocol),
//! server side, for Foxglove and Lichtblick: the same channel as a recording (`/gripper`, both
//! arms nested; ros2msg schema, CDR: `crate::cdr`), at the hub's decimated rate, each message
//! at its tick's time. Read-only: no client publishing, services or parameters.
//!
//! Frames a slow client could not take are skipped, never queued without bound, and the client
//! is told each time by a `status` warning with the count.

use super::Ctx;
use crate::cdr::{GRIPPER_SAMPLE_SCHEMA, GRIPPER_SAMPLE_TYPE, GRIPPER_TOPIC, encode_gripper};
use serde::Deserialize;
use std::collections::BTreeSet;
use std::net::TcpStream;
use std::time::Duration;
use tungstenite::Message;
use tungstenite::protocol::{Role, WebSocket};

/// The binary opcode of a message on a subscription.
const MESSAGE_DATA: u8 = 0x01;

/// The one advertised channel's id.
const CHANNEL_ID: u32 = 1;

#[derive(Deserialize)]
struct Subscription {
    id: u32,
    #[serde(rename = "channelId")]
    channel_id: u32,
}

#[derive(Deserialize)]
#[serde(tag = "op")]
enum ClientOp {
    #[serde(rename = "subscribe")]
    Subscribe { subscriptions: Vec<Subscription> },
    #[serde(rename = "unsubscribe")]
    Unsubscribe {
        #[serde(rename = "subscriptionIds")]
        subscription_ids: Vec<u32>,
    },
}

fn status(level: u8, message: &str) -> Message {
    Message::text(
        serde_json::json!({"op": "status", "level": level, "message": message}).to_string(),
    )
}

fn advertise() -> Message {
    let channel = serde_json::json!({"id": CHANNEL_ID, "topic": GRIPPER_TOPIC, "encoding": "cdr",
        "schemaName": GRIPPER_SAMPLE_TYPE, "schema": GRIPPER_SAMPLE_SCHEMA,
        "schemaEncoding": "ros2msg"});
    Message::text(serde_json::json!({"op": "advertise", "channels": [channel]}).to_string())
}

pub(super) fn serve(stream: TcpStream, ctx: &Ctx) {
    let _ = stream.set_read_timeout(Some(Duration::from_millis(5)));
    let _ = stream.set_write_timeout(Some(Duration::from_secs(2)));
    let mut ws = WebSocket::from_raw_socket(stream, Role::Server, None);
    let info = serde_json::json!({
        "op": "serverInfo",
        "name": format!("microgrip gripctl view: {}", ctx.gripper),
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {
            "gripper": ctx.gripper,
            "rate_hz": ctx.rate_hz.to_string(),
            "decimation": ctx.rates.decimation.to_string(),
            "log_time": "CLOCK_MONOTONIC of each tick's wake-up (ns)",
        },
        "sessionId": format!("{}-{}", std::process::id(), crate::monotonic_ns()),
    });
    if ws.send(Message::text(info.to_string())).is_err() || ws.send(advertise()).is_err() {
        return;
    }
    // The subscriptions' ids (a client may subscribe to the one channel more than once).
    let mut subs: BTreeSet<u32> = BTreeSet::new();
    let mut seen = 0u64;
    let mut payload = Vec::with_capacity(256);
    let mut out = Vec::with_capacity(512);
    loop {
        if let Some(f) = ctx.shared.next_after(seen, Duration::from_millis(10)) {
            if seen != 0 && f.seq > seen + 1 {
                let skipped = f.seq - seen - 1;
                if ws
                    .send(status(
                        1,
                        &format!("{skipped} frames skipped: this connection was too slow for them"),
                    ))
                    .is_err()
                {
                    return;
                }
            }
            seen = f.seq;
            // Nothing is encoded for a client that has not subscribed.
            let samples = if subs.is_empty() {
                &[][..]
            } else {
                &f.samples[..]
            };
            for k in samples {
                encode_gripper(&mut payload, &k.sample, k.missed, k.lost);
                for &sub in &subs {
                    out.clear();
                    out.push(MESSAGE_DATA);
                    out.extend_from_slice(&sub.to_le_bytes());
                    out.extend_from_slice(&k.sample.time_ns.to_le_bytes());
                    out.extend_from_slice(&payload);
                    if ws.write(Message::binary(out.clone())).is_err() {
                        return;
                    }
                }
            }
            if ws.flush().is_err() {
                return;
            }
        }
        if ctx.shared.ending.load(std::sync::atomic::Ordering::Relaxed) {
            let _ = ws.send(status(2, "the gripper's telemetry ended"));
            let _ = ws.close(None);
            return;
        }
        match super::incoming(ws.read()) {
            super::Incoming::Text(t) => match serde_json::from_str::<ClientOp>(t.as_str()) {
                Ok(ClientOp::Subscribe { subscriptions }) => {
                    for s in subscriptions {
                        if s.channel_id == CHANNEL_ID {
                            subs.insert(s.id);
                        } else if ws
                            .send(status(2, &format!("no channel {}", s.channel_id)))
                            .is_err()
                        {
                            return;
                        }
                    }
                }
                Ok(ClientOp::Unsubscribe { subscription_ids }) => {
                    for id in subscription_ids {
                        subs.remove(&id);
                    }
                }
                Err(e) => {
                    if ws
                        .send(status(
                            2,
                            &format!("not understood ({e}): this server is read-only"),
                        ))
                        .is_err()
                    {
                        return;
                    }
                }
            },
            super::Incoming::Nothing => {}
            super::Incoming::Closed => return,
        }
    }
}
