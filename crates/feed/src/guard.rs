//! Who may ask: the token (constant-time, URL-decoded), the `Host` a request names (DNS rebinding), and
//! for every request that changes state the `Origin` and a JSON content type (cross-site request
//! forgery: a page elsewhere can post a form, but not `application/json` without a preflight we never
//! grant).

use axum::http::{header, HeaderMap, Method};
use subtle::ConstantTimeEq;

/// The cookie the dashboard keeps the token in after its first load (HttpOnly: page scripts cannot read
/// it; SameSite=Strict: other sites' requests do not carry it).
pub const COOKIE: &str = "haulmon_token";

/// How a request proved it holds the token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Proof {
    /// No token needed (none configured), or `Authorization: Bearer` / the cookie.
    Held,
    /// `?token=` in the URL: the dashboard's first load; the response sets the cookie.
    Query,
}

pub struct Guard {
    token: Option<String>,
    /// Extra `Host` values allowed besides IP literals and localhost (lower case).
    hosts: Vec<String>,
}

fn same(a: &str, b: &str) -> bool {
    // Constant time over the bytes; the length is not secret.
    a.len() == b.len() && bool::from(a.as_bytes().ct_eq(b.as_bytes()))
}

/// The decoded value of `key` in a query string or a Cookie header's `k=v; k2=v2` list.
fn query_value(query: &str, key: &str) -> Option<String> {
    form_urlencoded::parse(query.as_bytes())
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.into_owned())
}

fn cookie_value(headers: &HeaderMap, key: &str) -> Option<String> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == key)
        .map(|(_, v)| {
            form_urlencoded::parse(format!("v={v}").as_bytes())
                .next()
                .map_or_else(String::new, |(_, v)| v.into_owned())
        })
}

/// The host part of a `Host` value: `name:port`, `1.2.3.4:port` or `[v6]:port`.
fn host_name(host: &str) -> &str {
    if let Some(rest) = host.strip_prefix('[') {
        return rest.split(']').next().unwrap_or("");
    }
    host.rsplit_once(':')
        .filter(|(_, port)| port.chars().all(|c| c.is_ascii_digit()))
        .map_or(host, |(name, _)| name)
}

impl Guard {
    pub fn new(token: Option<String>, hosts: &[String]) -> Guard {
        Guard {
            token: crate::given(token),
            hosts: hosts.iter().map(|h| h.to_ascii_lowercase()).collect(),
        }
    }

    pub fn has_token(&self) -> bool {
        self.token.is_some()
    }

    /// The token check; None when the request does not carry it.
    pub fn authorise(&self, headers: &HeaderMap, query: Option<&str>) -> Option<Proof> {
        let Some(token) = &self.token else {
            return Some(Proof::Held);
        };
        let bearer = headers
            .get_all(header::AUTHORIZATION)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .filter_map(|v| v.strip_prefix("Bearer "))
            .any(|t| same(t.trim(), token));
        if bearer || cookie_value(headers, COOKIE).is_some_and(|t| same(&t, token)) {
            return Some(Proof::Held);
        }
        query
            .and_then(|q| query_value(q, "token"))
            .is_some_and(|t| same(&t, token))
            .then_some(Proof::Query)
    }

    /// The cookie that replaces `?token=` after the dashboard's first load. `secure` when the request
    /// came through the TLS proxy.
    pub fn cookie(&self, secure: bool) -> Option<String> {
        let token = self.token.as_ref()?;
        let value: String = form_urlencoded::byte_serialize(token.as_bytes()).collect();
        Some(format!(
            "{COOKIE}={value}; HttpOnly; SameSite=Strict; Path=/{}",
            if secure { "; Secure" } else { "" }
        ))
    }

    /// A `Host` the feed answers to: an IP address, localhost, or one of `feed.hosts`. A page on another
    /// name that resolves to this machine (DNS rebinding) sends its own name and is refused.
    pub fn host_allowed(&self, host: Option<&str>) -> bool {
        let Some(host) = host else {
            return true; // HTTP/1.0 without Host: not a browser
        };
        let host = host.to_ascii_lowercase();
        let name = host_name(&host);
        name.parse::<std::net::IpAddr>().is_ok()
            || name == "localhost"
            || self.hosts.iter().any(|h| *h == host || *h == name)
    }

    /// Why a state-changing request is refused (status, message); None when it may go on.
    pub fn forgery(&self, method: &Method, headers: &HeaderMap) -> Option<(u16, String)> {
        if matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS) {
            return None;
        }
        let text = |name| headers.get(name).and_then(|v| v.to_str().ok());
        let json = text(header::CONTENT_TYPE).is_some_and(|t| {
            t.split(';')
                .next()
                .is_some_and(|m| m.trim().eq_ignore_ascii_case("application/json"))
        });
        if !json {
            return Some((
                415,
                "a request that changes state must be Content-Type: application/json".into(),
            ));
        }
        if text(header::HeaderName::from_static("sec-fetch-site")) == Some("cross-site") {
            return Some((403, "cross-site request refused".into()));
        }
        if let Some(origin) = text(header::ORIGIN) {
            let host = text(header::HOST).unwrap_or("");
            let same_origin = origin
                .strip_prefix("http://")
                .or_else(|| origin.strip_prefix("https://"))
                .is_some_and(|o| o.eq_ignore_ascii_case(host));
            if !same_origin {
                return Some((403, format!("Origin {origin} is not this feed ({host})")));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(*k, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn tokens_with_url_characters_work_in_every_carrier() {
        let g = Guard::new(Some("a+b/c=d%".into()), &[]);
        let none = HeaderMap::new();
        assert_eq!(
            g.authorise(&none, Some("token=a%2Bb%2Fc%3Dd%25")),
            Some(Proof::Query)
        );
        // A raw '+' in a query is a space: not the token.
        assert_eq!(g.authorise(&none, Some("token=a+b/c=d%25")), None);
        assert_eq!(
            g.authorise(&headers(&[("authorization", "Bearer a+b/c=d%")]), None),
            Some(Proof::Held)
        );
        let cookie = g.cookie(false).unwrap();
        let value = cookie.split(';').next().unwrap();
        assert_eq!(
            g.authorise(&headers(&[("cookie", value)]), None),
            Some(Proof::Held)
        );
        assert_eq!(
            g.authorise(&headers(&[("authorization", "Bearer a+b/c=d")]), None),
            None
        );
        assert_eq!(g.authorise(&none, None), None);
        assert_eq!(
            Guard::new(None, &[]).authorise(&none, None),
            Some(Proof::Held)
        );
    }

    #[test]
    fn hosts_and_forged_posts() {
        let g = Guard::new(None, &["dispatch.mine.example".into()]);
        for ok in [
            "127.0.0.1:8642",
            "[::1]:8642",
            "localhost:8642",
            "10.1.2.3",
            "Dispatch.Mine.Example:443",
        ] {
            assert!(g.host_allowed(Some(ok)), "{ok}");
        }
        assert!(!g.host_allowed(Some("evil.example")));
        assert!(!g.host_allowed(Some("evil.example:8642")));
        let post = Method::POST;
        let good = headers(&[
            ("content-type", "application/json"),
            ("host", "127.0.0.1:8642"),
            ("origin", "http://127.0.0.1:8642"),
        ]);
        assert_eq!(g.forgery(&post, &good), None);
        let form = headers(&[
            ("content-type", "application/x-www-form-urlencoded"),
            ("host", "127.0.0.1:8642"),
        ]);
        assert_eq!(g.forgery(&post, &form).unwrap().0, 415);
        let other = headers(&[
            ("content-type", "application/json"),
            ("host", "127.0.0.1:8642"),
            ("origin", "http://127.0.0.1:9000"),
        ]);
        assert_eq!(g.forgery(&post, &other).unwrap().0, 403);
        let null = headers(&[
            ("content-type", "application/json"),
            ("host", "127.0.0.1:8642"),
            ("origin", "null"),
        ]);
        assert_eq!(g.forgery(&post, &null).unwrap().0, 403);
        assert_eq!(g.forgery(&Method::GET, &form), None);
    }
}
