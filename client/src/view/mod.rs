//! `gripctl view` (issue #20): a live page of the gripper in the browser, and the same
//! channels over the Foxglove WebSocket protocol, on one port (docs/view.md).
//!
//! Threads, each with one job:
//! - the hub (`hub`): the one telemetry subscriber, at full rate; every page period it
//!   publishes a frame of decimated samples, the state and the tick-interval histogram;
//! - the commander: the one connection that sends the pages' commands (a second client of the
//!   daemon, so that a command waiting for its reply never holds up the telemetry);
//! - one thread per browser or Foxglove connection (at most [`MAX_CONNECTIONS`]), which sends
//!   the newest frame when there is one: a slow viewer misses frames, and is told, but never
//!   slows the hub or another viewer.
//!
//! Who may connect and who may command: [`access`].

pub mod access;
mod assets;
mod foxglove;
mod http;
pub mod hub;
mod page;

use crate::{ClientError, Gripper};
use access::{Access, Peer};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, mpsc};
use std::time::Duration;

/// Connections served at once; one more gets 503.
pub const MAX_CONNECTIONS: usize = 32;

/// The Foxglove WebSocket protocol's subprotocol name (its spec, `docs/spec.md` of
/// foxglove/ws-protocol).
pub const FOXGLOVE_PROTOCOL: &str = "foxglove.websocket.v1";

/// The cookie that carries the token after the page's first load.
const TOKEN_COOKIE: &str = "microgrip_token";

/// How to serve.
#[derive(Clone, Debug)]
pub struct ViewOptions {
    pub gripper: String,
    /// 127.0.0.1:8787 by default; beyond loopback a token is required.
    pub bind: SocketAddr,
    /// The token for a bind beyond loopback.
    pub token: Option<String>,
    /// Serve without the commands (the controls are shown disabled).
    pub read_only: bool,
    pub rates: hub::HubRates,
}

/// Why the page server could not start or ended.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error(transparent)]
    Client(#[from] ClientError),
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error(
        "binding to {0}, beyond loopback, needs a token (--token-file): anyone who can reach the port could otherwise watch and command the gripper"
    )]
    TokenRequired(SocketAddr),
    #[error(
        "a token is for a bind beyond loopback; on loopback ({0}) each connection's user is checked instead (an SSH tunnel keeps its user): leave out --token-file, or bind beyond loopback"
    )]
    TokenOnLoopback(SocketAddr),
    #[error("{0}")]
    Ended(String),
}

/// A command of a page, handed to the commander with where to answer.
struct Job {
    command: page::PageCommand,
    reply: mpsc::Sender<Result<crate::Ack, ClientError>>,
}

/// What every connection's thread needs.
struct Ctx {
    shared: Arc<hub::Shared>,
    access: Access,
    commands: Option<mpsc::Sender<Job>>,
    /// Why a page may not command, when it may not.
    read_only_why: Option<String>,
    gripper: String,
    rates: hub::HubRates,
    rate_hz: u32,
    rest_gap_um: f64,
    port: u16,
    live: AtomicUsize,
}

/// Where the server listens: the URL to open (with the token, if one is needed).
#[derive(Clone, Debug)]
pub struct ViewUrl {
    pub addr: SocketAddr,
    /// The page, with the token when one is needed.
    pub url: String,
    /// Where a Foxglove client connects.
    pub foxglove_url: String,
}

/// Serves until the daemon is gone (an error) or a stop was requested
/// ([`crate::signals::stop_on_signals`]: `Ok`). `on_ready` gets the URL once the port listens.
pub fn serve(opts: &ViewOptions, on_ready: impl FnOnce(&ViewUrl)) -> Result<(), ViewError> {
    let access = if opts.bind.ip().is_loopback() {
        if opts.token.is_some() {
            return Err(ViewError::TokenOnLoopback(opts.bind));
        }
        Access::LocalUsers {
            // SAFETY: geteuid has no preconditions.
            own_uid: unsafe { libc::geteuid() },
            group: domain_group(),
        }
    } else {
        Access::Token(
            opts.token
                .clone()
                .ok_or(ViewError::TokenRequired(opts.bind))?,
        )
    };
    // Connect first: a user who may not use the gripper (not in its group) gets the client's
    // own error and no page at all. iceoryx2's ports stay on the thread that made them, so
    // the hub and the commander connect on their own threads and report here.
    let shared = hub::Shared::new();
    let (ready_tx, ready_rx) = mpsc::channel::<Result<crate::State, ClientError>>();
    let rates = opts.rates;
    let hub_shared = shared.clone();
    let gripper = opts.gripper.clone();
    let hub = std::thread::Builder::new()
        .name("view-hub".into())
        .spawn(move || {
            let g = Gripper::connect(&gripper).and_then(|mut g| g.state().map(|s| (g, s)));
            let g = match g {
                Ok((g, s)) => {
                    let _ = ready_tx.send(Ok(s));
                    g
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return Ok(());
                }
            };
            let r = hub::run(g, rates, &hub_shared);
            hub_shared.end(r.as_ref().err().map(|e| e.to_string()));
            r
        })
        .expect("spawn the hub");
    let first = ready_rx
        .recv()
        .unwrap_or_else(|_| Err(ClientError::DaemonGone("the hub ended".into())))?;
    let (tx, rx) = mpsc::channel::<Job>();
    if !opts.read_only {
        let (ok_tx, ok_rx) = mpsc::channel::<Result<(), ClientError>>();
        let gripper = opts.gripper.clone();
        std::thread::Builder::new()
            .name("view-commander".into())
            .spawn(move || match Gripper::connect(&gripper) {
                Ok(g) => {
                    let _ = ok_tx.send(Ok(()));
                    run_commander(g, rx);
                }
                Err(e) => {
                    let _ = ok_tx.send(Err(e));
                }
            })
            .expect("spawn the commander");
        ok_rx
            .recv()
            .unwrap_or_else(|_| Err(ClientError::DaemonGone("the commander ended".into())))?;
    }
    let listener = TcpListener::bind(opts.bind).map_err(|source| ViewError::Bind {
        addr: opts.bind,
        source,
    })?;
    let addr = listener.local_addr().map_err(|source| ViewError::Bind {
        addr: opts.bind,
        source,
    })?;
    let ctx = Arc::new(Ctx {
        shared: shared.clone(),
        access,
        commands: (!opts.read_only).then_some(tx),
        read_only_why: opts
            .read_only
            .then(|| "this page server was started with --read-only".to_string()),
        gripper: opts.gripper.clone(),
        rates: opts.rates,
        rate_hz: first.rate_hz,
        rest_gap_um: first.rest_gap_um,
        port: addr.port(),
        live: AtomicUsize::new(0),
    });
    let host = if addr.ip().is_unspecified() {
        "127.0.0.1".to_string()
    } else {
        match addr {
            SocketAddr::V4(a) => a.ip().to_string(),
            SocketAddr::V6(a) => format!("[{}]", a.ip()),
        }
    };
    let url = match &opts.token {
        Some(t) if !addr.ip().is_loopback() => {
            format!("http://{host}:{}/?token={t}", addr.port())
        }
        _ => format!("http://{host}:{}/", addr.port()),
    };
    let foxglove_url = format!("ws://{host}:{}", addr.port());
    on_ready(&ViewUrl {
        addr,
        url,
        foxglove_url,
    });
    listener
        .set_nonblocking(true)
        .map_err(|source| ViewError::Bind {
            addr: opts.bind,
            source,
        })?;
    while !shared.ending.load(Ordering::Relaxed) {
        if crate::signals::stop_requested() {
            shared.end(None);
            let _ = hub.join();
            return Ok(());
        }
        match listener.accept() {
            Ok((stream, _)) => {
                let ctx = ctx.clone();
                if ctx.live.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
                    ctx.live.fetch_sub(1, Ordering::SeqCst);
                    let mut s = stream;
                    let _ = s.set_nonblocking(false);
                    let _ = http::respond(
                        &mut s,
                        "503 Service Unavailable",
                        "text/plain",
                        &[],
                        b"too many connections",
                    );
                    continue;
                }
                let _ = std::thread::Builder::new()
                    .name("view-conn".into())
                    .spawn(move || {
                        handle(stream, &ctx);
                        ctx.live.fetch_sub(1, Ordering::SeqCst);
                    });
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => eprintln!("view: accept: {e}"),
        }
    }
    // The connections tell their pages why it ended (`ended`) and close. Exiting before they
    // have written it resets the sockets, and a reset discards what was in flight: give them
    // that time, bounded.
    let drain_until = std::time::Instant::now() + Duration::from_secs(2);
    while ctx.live.load(Ordering::SeqCst) > 0 && std::time::Instant::now() < drain_until {
        std::thread::sleep(Duration::from_millis(10));
    }
    let why = shared.failure.lock().unwrap().clone();
    match hub.join() {
        Ok(Err(e)) => Err(ViewError::Client(e)),
        _ => Err(ViewError::Ended(
            why.unwrap_or_else(|| "the telemetry reader ended".into()),
        )),
    }
}

/// The group of the gripper domain this client uses (None for the default domain).
fn domain_group() -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    match microgrip_wire::domain::Domain::for_client() {
        microgrip_wire::domain::Domain::Dir(d) => std::fs::metadata(d).ok().map(|m| m.gid()),
        microgrip_wire::domain::Domain::Default => None,
    }
}

fn run_commander(mut g: Gripper, jobs: mpsc::Receiver<Job>) {
    while let Ok(job) = jobs.recv() {
        let r = match job.command {
            page::PageCommand::Open { opening_um } => g.set_opening_um(opening_um),
            page::PageCommand::Mode { mode } => g.set_mode(mode),
            page::PageCommand::Stop => g.stop(),
            page::PageCommand::ClearFault => g.clear_fault(),
        };
        let _ = job.reply.send(r);
    }
}

/// What a connection's read brought: a text message, nothing yet (the read timed out, so
/// that the frames go out between reads), or the end of the connection.
enum Incoming {
    Text(tungstenite::Utf8Bytes),
    Nothing,
    Closed,
}

fn incoming(r: tungstenite::Result<tungstenite::Message>) -> Incoming {
    use tungstenite::{Error, Message};
    match r {
        Ok(Message::Text(t)) => Incoming::Text(t),
        Ok(Message::Close(_)) => Incoming::Closed,
        Ok(_) => Incoming::Nothing,
        Err(Error::Io(e))
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) =>
        {
            Incoming::Nothing
        }
        Err(_) => Incoming::Closed,
    }
}

/// The addresses this server answers to on loopback (against DNS rebinding).
fn host_is_ours(host: Option<&str>, port: u16) -> bool {
    let Some(h) = host else { return false };
    ["127.0.0.1", "localhost", "[::1]"]
        .iter()
        .any(|n| h == format!("{n}:{port}"))
}

fn handle(mut stream: TcpStream, ctx: &Ctx) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_nodelay(true);
    let (Ok(local), Ok(peer_addr)) = (stream.local_addr(), stream.peer_addr()) else {
        return;
    };
    let req = match http::read_request(&mut stream) {
        Ok(r) => r,
        Err(e) => {
            let _ = http::respond(
                &mut stream,
                "400 Bad Request",
                "text/plain",
                &[],
                e.as_bytes(),
            );
            return;
        }
    };
    let token = req
        .query_param("token")
        .or_else(|| req.cookie(TOKEN_COOKIE))
        .map(str::to_string);
    let peer = match ctx.access.admit(local, peer_addr, token.as_deref()) {
        Ok(p) => p,
        Err(refusal) => {
            eprintln!("view: refused {peer_addr}: {refusal}");
            let _ = http::respond(
                &mut stream,
                "403 Forbidden",
                "text/plain; charset=utf-8",
                &[],
                refusal.0.as_bytes(),
            );
            return;
        }
    };
    if matches!(ctx.access, Access::LocalUsers { .. })
        && !host_is_ours(req.header("host"), ctx.port)
    {
        let _ = http::respond(
            &mut stream,
            "403 Forbidden",
            "text/plain",
            &[],
            b"this server answers to 127.0.0.1, localhost and [::1] only",
        );
        return;
    }
    if req.method != "GET" {
        let _ = http::respond(
            &mut stream,
            "405 Method Not Allowed",
            "text/plain",
            &[],
            b"GET only",
        );
        return;
    }
    if let Some(key) = req.websocket_key().map(str::to_string) {
        if req.offers_protocol(FOXGLOVE_PROTOCOL) {
            if http::accept_websocket(&mut stream, &key, Some(FOXGLOVE_PROTOCOL)).is_ok() {
                foxglove::serve(stream, ctx);
            }
            return;
        }
        if req.path == "/ws" {
            // Another site's page in the member's browser could open this socket: only
            // this server's own page may (its Origin is this server).
            let own_origin = req.header("host").map(|h| format!("http://{h}"));
            if req.header("origin").is_none() || req.header("origin") != own_origin.as_deref() {
                let _ = http::respond(
                    &mut stream,
                    "403 Forbidden",
                    "text/plain",
                    &[],
                    b"the page socket is for this server's own page (Origin mismatch)",
                );
                return;
            }
            if http::accept_websocket(&mut stream, &key, None).is_ok() {
                page::serve(stream, ctx, &peer);
            }
            return;
        }
        let _ = http::respond(
            &mut stream,
            "404 Not Found",
            "text/plain",
            &[],
            b"no such socket",
        );
        return;
    }
    let cookie = match (&peer, &token) {
        (Peer::WithToken, Some(t)) => vec![(
            "Set-Cookie",
            format!("{TOKEN_COOKIE}={t}; HttpOnly; SameSite=Strict; Path=/"),
        )],
        _ => vec![],
    };
    match assets::get(&req.path) {
        Some((ty, body)) => {
            let _ = http::respond(&mut stream, "200 OK", ty, &cookie, body);
        }
        None => {
            let _ = http::respond(
                &mut stream,
                "404 Not Found",
                "text/plain",
                &[],
                b"not found",
            );
        }
    }
}
