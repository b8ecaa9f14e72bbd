//! Who may use the page server's socket (issue #20). The gripper's own access model
//! (docs/deployment.md) admits the members of its group and nobody else; a page server run by
//! a member must not hand the gripper to every user of the machine who can open a TCP
//! connection to 127.0.0.1. So:
//!
//! - Bound to loopback (the default): each connection's peer is a local process, and the
//!   kernel knows its user (`/proc/net/tcp`, the way identd answers). It is admitted if it is
//!   this server's user, root, or a member of the gripper domain's group; anyone else gets
//!   403 and nothing, not even the state.
//! - Bound beyond loopback (`--bind`, an explicit choice): the peer's user is unknowable, so
//!   every request carries a token (`?token=` once, then a cookie) that the server's user
//!   chose or was given; without it, 403.
//!
//! Browsers add two ways in that are not the peer's choice: a page of another site that the
//! member visits can open a WebSocket to 127.0.0.1 (so the page socket requires an `Origin`
//! of this server), and DNS rebinding can aim another name at it (so `Host` must be this
//! server's address on loopback).

use std::fmt;
use std::net::{IpAddr, SocketAddr};

/// How connections are admitted.
#[derive(Clone, Debug)]
pub enum Access {
    /// Local peers by their user: this server's, root, or a member of `group`.
    LocalUsers {
        own_uid: u32,
        /// The gripper domain's group (None for the default domain, which is one user's).
        group: Option<u32>,
    },
    /// Any peer with the token.
    Token(String),
}

/// Why a connection was refused (sent to the peer as the 403's body, and logged).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Refusal(pub String);

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Who was admitted.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Peer {
    LocalUser(u32),
    WithToken,
}

impl fmt::Display for Peer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Peer::LocalUser(uid) => {
                let name =
                    microgrip_wire::domain::user_name(*uid).unwrap_or_else(|| format!("uid {uid}"));
                write!(f, "{name}")
            }
            Peer::WithToken => f.write_str("a holder of the token"),
        }
    }
}

impl Access {
    /// Admits or refuses the connection from `peer` to `local`, given the token the request
    /// presented (from its query or cookie).
    pub fn admit(
        &self,
        local: SocketAddr,
        peer: SocketAddr,
        token: Option<&str>,
    ) -> Result<Peer, Refusal> {
        match self {
            Access::Token(want) => match token {
                Some(t) if constant_time_eq(t.as_bytes(), want.as_bytes()) => Ok(Peer::WithToken),
                Some(_) => Err(Refusal("wrong token".into())),
                None => Err(Refusal(
                    "this page server is bound beyond loopback: open the URL with its ?token= \
                     (printed when it started)"
                        .into(),
                )),
            },
            Access::LocalUsers { own_uid, group } => {
                if !peer.ip().is_loopback() {
                    return Err(Refusal(format!(
                        "{} is not a local peer, and this server admits local users only",
                        peer.ip()
                    )));
                }
                let uid = peer_uid(local, peer).map_err(|e| {
                    Refusal(format!("the peer's user could not be found ({e}): refused"))
                })?;
                if uid == *own_uid || uid == 0 {
                    return Ok(Peer::LocalUser(uid));
                }
                let name =
                    microgrip_wire::domain::user_name(uid).unwrap_or_else(|| format!("uid {uid}"));
                match group {
                    Some(gid)
                        if microgrip_wire::domain::user_groups(uid)
                            .is_some_and(|g| g.contains(gid)) =>
                    {
                        Ok(Peer::LocalUser(uid))
                    }
                    Some(gid) => {
                        let group = microgrip_wire::domain::group_name(*gid)
                            .unwrap_or_else(|| format!("gid {gid}"));
                        Err(Refusal(format!(
                            "{name} is not a member of the gripper's group {group}: refused"
                        )))
                    }
                    None => Err(Refusal(format!(
                        "{name} is not this page server's user, and the gripper's domain is \
                         this user's alone: refused"
                    ))),
                }
            }
        }
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

/// The user owning the local socket at `peer` that is connected to `local`: the row of
/// `/proc/net/tcp` (or `tcp6`) whose local address is `peer` and remote address `local`.
pub fn peer_uid(local: SocketAddr, peer: SocketAddr) -> std::io::Result<u32> {
    let table = match peer.ip() {
        IpAddr::V4(_) => "/proc/net/tcp",
        IpAddr::V6(_) => "/proc/net/tcp6",
    };
    let text = std::fs::read_to_string(table)?;
    find_uid(&text, local, peer).ok_or_else(|| {
        std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("no socket {peer} connected to {local} in {table}"),
        )
    })
}

/// The uid column of the row `peer` -> `local` in a `/proc/net/tcp{,6}` table.
fn find_uid(table: &str, local: SocketAddr, peer: SocketAddr) -> Option<u32> {
    let want_local = proc_addr(peer);
    let want_remote = proc_addr(local);
    table.lines().skip(1).find_map(|line| {
        let f: Vec<&str> = line.split_whitespace().collect();
        // sl local_address rem_address st tx:rx tr:when retrnsmt uid ...
        (f.len() > 7
            && f[1].eq_ignore_ascii_case(&want_local)
            && f[2].eq_ignore_ascii_case(&want_remote))
        .then(|| f[7].parse().ok())
        .flatten()
    })
}

/// An address as `/proc/net/tcp` prints it: the address's 32-bit words in the host's byte
/// order as hex, a colon, the port in hex.
fn proc_addr(a: SocketAddr) -> String {
    let addr = match a.ip() {
        IpAddr::V4(ip) => format!("{:08X}", u32::from_ne_bytes(ip.octets())),
        IpAddr::V6(ip) => ip
            .octets()
            .chunks(4)
            .map(|w| format!("{:08X}", u32::from_ne_bytes(w.try_into().unwrap())))
            .collect(),
    };
    format!("{addr}:{:04X}", a.port())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::{TcpListener, TcpStream};

    #[test]
    fn the_peer_of_a_loopback_connection_is_this_process_user() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let local = l.local_addr().unwrap();
        let _c = TcpStream::connect(local).unwrap();
        let (_s, peer) = l.accept().unwrap();
        // SAFETY: geteuid has no preconditions.
        let me = unsafe { libc::geteuid() };
        assert_eq!(peer_uid(local, peer).unwrap(), me);
    }

    #[test]
    fn a_row_is_matched_by_both_addresses_and_gives_its_uid() {
        let table = "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode\n\
   0: 0100007F:1F90 00000000:0000 0A 00000000:00000000 00:00000000 00000000  1000        0 1\n\
   1: 0100007F:D431 0100007F:1F90 01 00000000:00000000 00:00000000 00000000  1234        0 2\n\
   2: 0100007F:1F90 0100007F:D431 01 00000000:00000000 00:00000000 00000000  1000        0 3\n";
        let server: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let client: SocketAddr = "127.0.0.1:54321".parse().unwrap();
        if cfg!(target_endian = "little") {
            assert_eq!(find_uid(table, server, client), Some(1234));
            let other: SocketAddr = "127.0.0.1:54322".parse().unwrap();
            assert_eq!(find_uid(table, server, other), None);
        }
    }

    #[test]
    fn a_token_server_refuses_a_missing_or_wrong_token() {
        let a = Access::Token("s3cret".into());
        let l: SocketAddr = "10.0.0.1:8787".parse().unwrap();
        let p: SocketAddr = "10.0.0.2:40000".parse().unwrap();
        assert!(a.admit(l, p, None).is_err());
        assert!(a.admit(l, p, Some("s3cre")).is_err());
        assert!(a.admit(l, p, Some("s3cret!")).is_err());
        assert_eq!(a.admit(l, p, Some("s3cret")), Ok(Peer::WithToken));
    }

    #[test]
    fn a_local_users_server_refuses_a_peer_beyond_loopback() {
        let a = Access::LocalUsers {
            own_uid: 1000,
            group: None,
        };
        let l: SocketAddr = "10.0.0.1:8787".parse().unwrap();
        let p: SocketAddr = "10.0.0.2:40000".parse().unwrap();
        assert!(a.admit(l, p, None).is_err());
    }
}
