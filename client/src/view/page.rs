//! The page's own socket (`/ws`): the server sends `hello`, then a `frame` per page period (the
//! hub's JSON, as it is); the page sends commands, each answered by a `reply` with its id.
//! docs/view.md lists the messages.

use super::Ctx;
use super::access::Peer;
use crate::{ClientError, Mode};
use serde::Deserialize;
use std::net::TcpStream;
use std::time::Duration;
use tungstenite::Message;
use tungstenite::protocol::{Role, WebSocket};

/// A page's command.
#[derive(Clone, Debug, PartialEq)]
pub enum PageCommand {
    Open { opening_um: f64 },
    Mode { mode: Mode },
    Stop,
    ClearFault,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Request {
    id: u64,
    op: String,
    #[serde(default)]
    opening_um: Option<f64>,
    #[serde(default)]
    mode: Option<String>,
}

/// The page's JSON as a command, or why it is none.
fn parse(text: &str) -> Result<(u64, PageCommand), (u64, String)> {
    let r: Request = serde_json::from_str(text).map_err(|e| (0, format!("bad request: {e}")))?;
    let c = match r.op.as_str() {
        "open" => PageCommand::Open {
            opening_um: r
                .opening_um
                .ok_or((r.id, "open needs opening_um".to_string()))?,
        },
        "mode" => {
            let name = r.mode.ok_or((r.id, "mode needs a mode".to_string()))?;
            PageCommand::Mode {
                mode: Mode::from_name(&name).ok_or((
                    r.id,
                    format!("unknown mode {name:?} (one of {})", Mode::names()),
                ))?,
            }
        }
        "stop" => PageCommand::Stop,
        "clear_fault" => PageCommand::ClearFault,
        other => {
            return Err((
                r.id,
                format!("unknown op {other:?} (open, mode, stop, clear_fault)"),
            ));
        }
    };
    Ok((r.id, c))
}

fn reply_json(id: u64, r: Result<crate::Ack, String>) -> String {
    match r {
        Ok(a) => serde_json::json!({"op": "reply", "id": id, "ok": true,
            "effective_tick": a.effective_tick})
        .to_string(),
        Err(e) => serde_json::json!({"op": "reply", "id": id, "ok": false, "error": e}).to_string(),
    }
}

pub(super) fn serve(stream: TcpStream, ctx: &Ctx, peer: &Peer) {
    // Reads wait at most 5 ms, so that frames go out between them; a write that cannot go
    // for 2 s means a viewer that stopped reading: it is dropped.
    let _ = stream.set_read_timeout(Some(Duration::from_millis(5)));
    let _ = stream.set_write_timeout(Some(Duration::from_secs(2)));
    let mut ws = WebSocket::from_raw_socket(stream, Role::Server, None);
    let can_command = ctx.commands.is_some();
    let hello = serde_json::json!({
        "op": "hello",
        "gripper": ctx.gripper,
        "viewer": peer.to_string(),
        "can_command": can_command,
        "read_only_because": ctx.read_only_why,
        "rate_hz": ctx.rate_hz,
        "decimation": ctx.rates.decimation,
        "frame_hz": ctx.rates.frame_hz,
        "rest_gap_um": ctx.rest_gap_um,
        // The mode selector's choices come from the vocabulary (a new mode needs no page edit).
        "modes": microgrip_wire::Mode::ALL.map(|m| m.name()),
    });
    if ws.send(Message::text(hello.to_string())).is_err() {
        return;
    }
    let mut seen = 0u64;
    loop {
        if let Some(f) = ctx.shared.next_after(seen, Duration::from_millis(10)) {
            seen = f.seq;
            if ws.send(Message::Text(f.page_json.clone())).is_err() {
                return;
            }
        }
        if ctx.shared.ending.load(std::sync::atomic::Ordering::Relaxed) {
            let why = ctx.shared.failure.lock().unwrap().clone();
            let _ = ws.send(Message::text(
                serde_json::json!({"op": "ended", "why": why}).to_string(),
            ));
            let _ = ws.close(None);
            return;
        }
        match super::incoming(ws.read()) {
            super::Incoming::Text(t) => {
                let answer = match parse(t.as_str()) {
                    Err((id, why)) => reply_json(id, Err(why)),
                    Ok((id, cmd)) => match &ctx.commands {
                        None => reply_json(
                            id,
                            Err(ctx
                                .read_only_why
                                .clone()
                                .unwrap_or_else(|| "read-only".into())),
                        ),
                        Some(tx) => {
                            let (rtx, rrx) = std::sync::mpsc::channel();
                            let sent = tx.send(super::Job {
                                command: cmd,
                                reply: rtx,
                            });
                            let r = match sent {
                                Err(_) => Err("the commander has ended".to_string()),
                                Ok(()) => match rrx.recv() {
                                    Ok(r) => r.map_err(|e| describe(&e)),
                                    Err(_) => Err("the commander has ended".to_string()),
                                },
                            };
                            reply_json(id, r)
                        }
                    },
                };
                if ws.send(Message::text(answer)).is_err() {
                    return;
                }
            }
            super::Incoming::Nothing => {}
            super::Incoming::Closed => return,
        }
    }
}

/// A client error as the page shows it.
fn describe(e: &ClientError) -> String {
    e.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse_and_bad_ones_say_why() {
        assert_eq!(
            parse(r#"{"id":3,"op":"open","opening_um":95.5}"#),
            Ok((3, PageCommand::Open { opening_um: 95.5 }))
        );
        assert_eq!(
            parse(r#"{"id":4,"op":"mode","mode":"rst"}"#),
            Ok((4, PageCommand::Mode { mode: Mode::Rst }))
        );
        assert_eq!(parse(r#"{"id":5,"op":"stop"}"#), Ok((5, PageCommand::Stop)));
        let (id, why) = parse(r#"{"id":6,"op":"mode","mode":"fast"}"#).unwrap_err();
        assert_eq!(id, 6);
        assert!(why.contains("unknown mode"), "{why}");
        assert!(parse(r#"{"id":7,"op":"open"}"#).is_err());
        assert!(parse(r#"{"id":8,"op":"launch"}"#).is_err());
        assert!(parse(r#"{"id":9,"op":"stop","volts":300}"#).is_err());
        assert!(parse("not json").is_err());
    }
}
