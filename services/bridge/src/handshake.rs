//! The subprotocol name of the Foxglove WebSocket protocol, old and new.
//!
//! Viewers written against the protocol's specification (older Foxglove and Lichtblick
//! releases, `@foxglove/ws-protocol` clients) ask for `foxglove.websocket.v1`; the Foxglove SDK's
//! server only accepts its new name `foxglove.sdk.v1`, the same protocol (message for message)
//! under another name. The bridge's front door ([`crate::net`]) takes the client's HTTP upgrade
//! request, offers the SDK the name it knows, and answers the client with the name the client
//! asked for. Both functions here work on the HTTP head only (no I/O); the WebSocket accept key
//! does not depend on the subprotocol, so the rewritten handshake stays valid.

/// The protocol's name in its specification (what older viewers offer).
pub const LEGACY: &str = "foxglove.websocket.v1";
/// The name the Foxglove SDK's server accepts.
pub const SDK: &str = "foxglove.sdk.v1";

/// Largest HTTP head the front door reads, bytes.
pub const MAX_HEAD: usize = 16 * 1024;

/// The end of the HTTP head in `buf` (the index after `\r\n\r\n`), once it is complete.
pub fn head_end(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == b"\r\n\r\n").map(|i| i + 4)
}

fn is_protocol_header(line: &str) -> bool {
    line.split_once(':')
        .is_some_and(|(name, _)| name.trim().eq_ignore_ascii_case("sec-websocket-protocol"))
}

/// The client's request head with `foxglove.websocket.v1` offered to the SDK as
/// `foxglove.sdk.v1`; `legacy` is true when the client offered only the old name (its answer
/// must then name that). A head that is not UTF-8 passes unchanged.
pub fn rewrite_request(head: &[u8]) -> (Vec<u8>, bool) {
    let Ok(text) = std::str::from_utf8(head) else {
        return (head.to_vec(), false);
    };
    let offered: Vec<String> = text
        .split("\r\n")
        .filter(|l| is_protocol_header(l))
        .flat_map(|l| {
            let v = l.split_once(':').map_or("", |(_, v)| v);
            v.split(',')
                .map(|p| p.trim().to_string())
                .collect::<Vec<_>>()
        })
        .collect();
    let legacy = offered.iter().any(|p| p == LEGACY) && !offered.iter().any(|p| p == SDK);
    if !legacy {
        return (head.to_vec(), false);
    }
    let lines: Vec<String> = text
        .split("\r\n")
        .map(|l| {
            if is_protocol_header(l) {
                let (name, v) = l.split_once(':').unwrap_or((l, ""));
                let names: Vec<&str> = v
                    .split(',')
                    .map(|p| if p.trim() == LEGACY { SDK } else { p.trim() })
                    .collect();
                format!("{name}: {}", names.join(", "))
            } else {
                l.to_string()
            }
        })
        .collect();
    (lines.join("\r\n").into_bytes(), true)
}

/// The server's response head, answering `foxglove.websocket.v1` where the SDK chose
/// `foxglove.sdk.v1` (only when `legacy`).
pub fn rewrite_response(head: &[u8], legacy: bool) -> Vec<u8> {
    let Ok(text) = std::str::from_utf8(head) else {
        return head.to_vec();
    };
    if !legacy {
        return head.to_vec();
    }
    text.split("\r\n")
        .map(|l| {
            if is_protocol_header(l) && l.split_once(':').is_some_and(|(_, v)| v.trim() == SDK) {
                let (name, _) = l.split_once(':').unwrap_or((l, ""));
                format!("{name}: {LEGACY}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\r\n")
        .into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    const REQ: &str = "GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nsec-websocket-protocol: foxglove.websocket.v1\r\n\r\n";

    #[test]
    fn an_old_viewer_is_offered_to_the_sdk_under_the_new_name_and_answered_in_its_own() {
        assert_eq!(head_end(REQ.as_bytes()), Some(REQ.len()));
        let (req, legacy) = rewrite_request(REQ.as_bytes());
        let req = String::from_utf8(req).unwrap_or_default();
        assert!(legacy);
        assert!(
            req.contains("sec-websocket-protocol: foxglove.sdk.v1\r\n\r\n"),
            "{req}"
        );
        assert!(req.contains("Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"));
        let res = "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\nsec-websocket-accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n\r\n";
        let res = String::from_utf8(rewrite_response(res.as_bytes(), true)).unwrap_or_default();
        assert!(
            res.contains("sec-websocket-protocol: foxglove.websocket.v1\r\n"),
            "{res}"
        );
        assert!(res.contains("s3pPLMBiTxaQ9kYGzzhZRbK+xOo="));
        assert!(res.ends_with("\r\n\r\n"));
    }

    #[test]
    fn a_viewer_that_knows_the_new_name_passes_unchanged() {
        let both = REQ.replace(
            "foxglove.websocket.v1",
            "foxglove.websocket.v1, foxglove.sdk.v1",
        );
        let (req, legacy) = rewrite_request(both.as_bytes());
        assert!(!legacy);
        assert_eq!(req, both.as_bytes());
        let none = REQ.replace("sec-websocket-protocol: foxglove.websocket.v1\r\n", "");
        assert_eq!(rewrite_request(none.as_bytes()), (none.into_bytes(), false));
        let res = b"HTTP/1.1 400 Bad Request\r\n\r\n";
        assert_eq!(rewrite_response(res, true), res.to_vec());
        assert_eq!(head_end(b"GET / HTTP/1.1\r\n"), None);
    }
}
