//! Who may open the page and drive: a random session token, the `Host` of every request and the
//! `Origin` of the WebSocket's upgrade (the threat model is in docs/station.md).
//!
//! - [`Token`]: 128 bits from the operating system's randomness (`getrandom`), made when the
//!   station starts and printed in its URL (`http://127.0.0.1:8080/?token=...`, as Jupyter
//!   prints its own). The page (`/`) and the WebSocket (`/ws`) both require it as the query
//!   parameter `token`; it is compared in constant time ([`Token::matches`], the `subtle` crate),
//!   so the time of a refusal says nothing about how much of a guess was right.
//! - [`Access::check_host`]: the request's `Host` must be the bound address (or `localhost` with
//!   the bound port when the station is bound to loopback), so a page of another site whose name
//!   was made to resolve to this machine (DNS rebinding) is refused.
//! - [`Access::check_origin`]: a WebSocket upgrade must come from the page the station served,
//!   `Origin: http://` + the accepted `Host`, so a page of another origin that the operator has
//!   open in the same browser cannot connect (browsers send `Origin` on every WebSocket
//!   handshake and a page cannot forge it).
//!
//! A refusal is a [`Refusal`]: one line, answered as HTTP 403 before anything is upgraded or
//! served, so nothing moves.

use std::net::SocketAddr;

use subtle::ConstantTimeEq;

/// Bytes of randomness in a token (128 bits, 32 hexadecimal digits).
pub const TOKEN_BYTES: usize = 16;

/// A session token: [`TOKEN_BYTES`] random bytes, written as lowercase hexadecimal.
#[derive(Clone, PartialEq, Eq)]
pub struct Token {
    hex: String,
}

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Not in logs or panics by accident.
        f.write_str("Token(..)")
    }
}

impl Token {
    /// A new token from the operating system's randomness.
    ///
    /// # Errors
    /// The operating system has no randomness to give (one line).
    pub fn random() -> Result<Self, String> {
        let mut bytes = [0u8; TOKEN_BYTES];
        getrandom::fill(&mut bytes)
            .map_err(|e| format!("no randomness for the session token: {e}"))?;
        Ok(Self::from_bytes(&bytes))
    }

    /// The token of these bytes (tests use a known one).
    pub fn from_bytes(bytes: &[u8; TOKEN_BYTES]) -> Self {
        let hex = bytes.iter().map(|b| format!("{b:02x}")).collect();
        Self { hex }
    }

    /// The token as it goes in the URL.
    pub fn as_str(&self) -> &str {
        &self.hex
    }

    /// Whether `candidate` is this token, in time that does not depend on where the two first
    /// differ (a candidate of another length is refused at once: the length is public).
    pub fn matches(&self, candidate: &str) -> bool {
        constant_time_eq(self.hex.as_bytes(), candidate.as_bytes())
    }
}

/// `a == b` in time independent of the contents (`subtle`'s `ConstantTimeEq`, which keeps the
/// compiler from turning the comparison into an early exit); slices of different lengths are
/// unequal at once.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && bool::from(a.ct_eq(b))
}

/// Why a request was refused: one line, sent as the body of an HTTP 403.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Refusal(pub String);

/// The station's access rules: its token and the address it is bound to.
#[derive(Debug, Clone)]
pub struct Access {
    token: Token,
    bound: SocketAddr,
}

impl Access {
    /// The rules for a station bound to `bound` with `token`.
    pub fn new(token: Token, bound: SocketAddr) -> Self {
        Self { token, bound }
    }

    /// The token.
    pub fn token(&self) -> &Token {
        &self.token
    }

    /// The bound address.
    pub fn bound(&self) -> SocketAddr {
        self.bound
    }

    /// The URL to open: the bound address with the token, as the station prints it.
    pub fn url(&self) -> String {
        format!("http://{}/?token={}", self.bound, self.token.as_str())
    }

    /// The `Host` values accepted: the bound address as written in a URL (`127.0.0.1:8080`,
    /// `[::1]:8080`) and, when bound to loopback, `localhost` with the port (browsers resolve
    /// `localhost` to loopback themselves, so it cannot be rebound).
    pub fn hosts(&self) -> Vec<String> {
        let mut hosts = vec![self.bound.to_string()];
        if self.bound.ip().is_loopback() {
            hosts.push(format!("localhost:{}", self.bound.port()));
        }
        hosts
    }

    /// Checks the `Host` header (`None`: missing); returns the accepted host.
    ///
    /// # Errors
    /// A missing `Host` or one that is not the bound address.
    pub fn check_host<'a>(&self, host: Option<&'a str>) -> Result<&'a str, Refusal> {
        let Some(host) = host else {
            return Err(Refusal(
                "refused: the request has no Host header".to_owned(),
            ));
        };
        if self
            .hosts()
            .iter()
            .any(|h| h.eq_ignore_ascii_case(host.trim()))
        {
            Ok(host.trim())
        } else {
            Err(Refusal(format!(
                "refused: Host {:?} is not this station's address {} (a page reaching it under another name is refused)",
                clip(host),
                self.bound
            )))
        }
    }

    /// Checks the `token` parameter of a query string (`None`: no query).
    ///
    /// # Errors
    /// No token, or a token that is not this station's.
    pub fn check_token(&self, query: Option<&str>) -> Result<(), Refusal> {
        let given = query.and_then(|q| {
            q.split('&')
                .find_map(|pair| pair.strip_prefix("token="))
                .map(|t| t.to_owned())
        });
        match given {
            None => Err(Refusal(
                "refused: no token; open the address the station printed (it ends in ?token=...)"
                    .to_owned(),
            )),
            Some(t) if self.token.matches(&t) => Ok(()),
            Some(_) => Err(Refusal(
                "refused: wrong token; open the address the station printed at its start"
                    .to_owned(),
            )),
        }
    }

    /// Checks the `Origin` of a WebSocket upgrade against the accepted `host`: it must be
    /// `http://` + `host`, the page this station served.
    ///
    /// # Errors
    /// A missing `Origin` or another one.
    pub fn check_origin(&self, origin: Option<&str>, host: &str) -> Result<(), Refusal> {
        let expected = format!("http://{host}");
        match origin {
            Some(o) if o.trim().eq_ignore_ascii_case(&expected) => Ok(()),
            Some(o) => Err(Refusal(format!(
                "refused: Origin {:?} is not this station's page {expected}",
                clip(o)
            ))),
            None => Err(Refusal(format!(
                "refused: no Origin header; only the station's own page ({expected}) may connect"
            ))),
        }
    }
}

/// A header value as shown in a refusal: at most 80 characters.
fn clip(text: &str) -> String {
    text.chars().take(80).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn access() -> Access {
        let token = Token::from_bytes(&[0xab; TOKEN_BYTES]);
        Access::new(token, "127.0.0.1:8080".parse().expect("address"))
    }

    #[test]
    fn the_constant_time_compare_is_equality() {
        assert!(constant_time_eq(b"", b""));
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"abc", b"xbc"));
        assert!(!constant_time_eq(b"abc", b"ab"));
        assert!(!constant_time_eq(b"ab", b"abc"));
        // Every single-byte change of a token is caught, wherever it is.
        let token = Token::from_bytes(&[7; TOKEN_BYTES]);
        let good = token.as_str().to_owned();
        assert!(token.matches(&good));
        for i in 0..good.len() {
            let mut bad = good.clone().into_bytes();
            bad[i] = if bad[i] == b'0' { b'1' } else { b'0' };
            let bad = String::from_utf8(bad).expect("ascii");
            assert!(!token.matches(&bad), "changed at {i}");
        }
    }

    #[test]
    fn tokens_are_random_hex_and_not_logged() {
        let a = Token::random().expect("randomness");
        let b = Token::random().expect("randomness");
        assert_eq!(a.as_str().len(), 2 * TOKEN_BYTES);
        assert!(a.as_str().bytes().all(|c| c.is_ascii_hexdigit()));
        // 128 random bits: equal only if the generator is broken.
        assert_ne!(a, b);
        assert_eq!(format!("{a:?}"), "Token(..)");
    }

    #[test]
    fn host_token_and_origin_are_checked() {
        let a = access();
        let good = a.token().as_str().to_owned();
        assert_eq!(a.url(), format!("http://127.0.0.1:8080/?token={good}"));
        assert_eq!(a.check_host(Some("127.0.0.1:8080")), Ok("127.0.0.1:8080"));
        assert_eq!(a.check_host(Some("localhost:8080")), Ok("localhost:8080"));
        let e = a
            .check_host(Some("evil.example:8080"))
            .expect_err("foreign");
        assert!(e.0.contains("evil.example"), "{e}");
        assert!(a.check_host(Some("127.0.0.1:9999")).is_err());
        assert!(a.check_host(None).is_err());
        assert_eq!(a.check_token(Some(&format!("token={good}"))), Ok(()));
        assert_eq!(a.check_token(Some(&format!("x=1&token={good}"))), Ok(()));
        assert!(
            a.check_token(None)
                .expect_err("none")
                .0
                .contains("no token")
        );
        assert!(a.check_token(Some("x=1")).is_err());
        assert!(
            a.check_token(Some("token=00"))
                .expect_err("wrong")
                .0
                .contains("wrong token")
        );
        assert_eq!(
            a.check_origin(Some("http://127.0.0.1:8080"), "127.0.0.1:8080"),
            Ok(())
        );
        assert!(
            a.check_origin(Some("http://attacker.example"), "127.0.0.1:8080")
                .is_err()
        );
        assert!(a.check_origin(None, "127.0.0.1:8080").is_err());
        // The Origin must match the host the request came to, not any accepted one.
        assert!(
            a.check_origin(Some("http://localhost:8080"), "127.0.0.1:8080")
                .is_err()
        );
        // Not loopback: no `localhost`.
        let lan = Access::new(
            Token::from_bytes(&[1; TOKEN_BYTES]),
            "10.0.0.5:8080".parse().expect("address"),
        );
        assert!(lan.check_host(Some("localhost:8080")).is_err());
        assert!(lan.check_host(Some("10.0.0.5:8080")).is_ok());
    }
}
