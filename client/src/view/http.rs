//! The page server's HTTP side: one request per connection (GET only), its head parsed with
//! `httparse`; a WebSocket upgrade is answered here and the socket handed on.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

/// The longest request head admitted.
const MAX_HEAD: usize = 16 * 1024;

/// A parsed request head.
#[derive(Debug, Default)]
pub struct Request {
    pub method: String,
    pub path: String,
    pub query: String,
    pub headers: Vec<(String, String)>,
}

impl Request {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// A `key=value` of the query string.
    pub fn query_param(&self, key: &str) -> Option<&str> {
        self.query
            .split('&')
            .filter_map(|kv| kv.split_once('='))
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v)
    }

    pub fn cookie(&self, key: &str) -> Option<&str> {
        self.header("cookie")?
            .split(';')
            .filter_map(|kv| kv.trim().split_once('='))
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v)
    }

    /// A WebSocket upgrade request, with its key.
    pub fn websocket_key(&self) -> Option<&str> {
        let upgrade = self
            .header("upgrade")
            .is_some_and(|u| u.eq_ignore_ascii_case("websocket"));
        upgrade.then(|| self.header("sec-websocket-key")).flatten()
    }

    /// Whether the client offered this WebSocket subprotocol.
    pub fn offers_protocol(&self, name: &str) -> bool {
        self.headers
            .iter()
            .filter(|(n, _)| n.eq_ignore_ascii_case("sec-websocket-protocol"))
            .flat_map(|(_, v)| v.split(','))
            .any(|p| p.trim() == name)
    }
}

/// Reads and parses one request head (within 5 s).
pub fn read_request(stream: &mut TcpStream) -> Result<Request, String> {
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .map_err(|e| e.to_string())?;
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    loop {
        let n = stream.read(&mut chunk).map_err(|e| e.to_string())?;
        if n == 0 {
            return Err("the connection closed before a whole request".into());
        }
        buf.extend_from_slice(&chunk[..n]);
        let mut headers = [httparse::EMPTY_HEADER; 64];
        let mut req = httparse::Request::new(&mut headers);
        match req.parse(&buf) {
            Ok(httparse::Status::Complete(_)) => {
                let target = req.path.unwrap_or("/");
                let (path, query) = target.split_once('?').unwrap_or((target, ""));
                return Ok(Request {
                    method: req.method.unwrap_or("").to_string(),
                    path: path.to_string(),
                    query: query.to_string(),
                    headers: req
                        .headers
                        .iter()
                        .map(|h| {
                            (
                                h.name.to_string(),
                                String::from_utf8_lossy(h.value).into_owned(),
                            )
                        })
                        .collect(),
                });
            }
            Ok(httparse::Status::Partial) if buf.len() < MAX_HEAD => continue,
            Ok(httparse::Status::Partial) => return Err("request head too long".into()),
            Err(e) => return Err(format!("bad request: {e}")),
        }
    }
}

/// Writes a whole response and closes the exchange.
pub fn respond(
    stream: &mut TcpStream,
    status: &str,
    content_type: &str,
    extra_headers: &[(&str, String)],
    body: &[u8],
) -> std::io::Result<()> {
    let mut head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n",
        body.len()
    );
    for (k, v) in extra_headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes())?;
    stream.write_all(body)?;
    stream.flush()
}

/// Answers a WebSocket upgrade (RFC 6455's accept key), with `protocol` if one was chosen.
pub fn accept_websocket(
    stream: &mut TcpStream,
    key: &str,
    protocol: Option<&str>,
) -> std::io::Result<()> {
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    let mut head = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Accept: {accept}\r\n"
    );
    if let Some(p) = protocol {
        head.push_str(&format!("Sec-WebSocket-Protocol: {p}\r\n"));
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes())?;
    stream.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_cookie_and_protocols_are_read_from_the_head() {
        let r = Request {
            method: "GET".into(),
            path: "/ws".into(),
            query: "a=1&token=xyz".into(),
            headers: vec![
                ("Cookie".into(), "x=1; microgrip_token=abc".into()),
                (
                    "Sec-WebSocket-Protocol".into(),
                    "foxglove.sdk.v1, foxglove.websocket.v1".into(),
                ),
            ],
        };
        assert_eq!(r.query_param("token"), Some("xyz"));
        assert_eq!(r.cookie("microgrip_token"), Some("abc"));
        assert!(r.offers_protocol("foxglove.websocket.v1"));
        assert!(!r.offers_protocol("foxglove"));
        assert_eq!(r.websocket_key(), None);
    }
}
