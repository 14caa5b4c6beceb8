//! The HTTP/1.1 server under the feed's routes: our own accept loop on tokio, so that the connection cap,
//! the request-line checks and hyper's limits and timeouts hold for every connection.
//!
//! Per connection: a permit from the connection cap (none left: a fixed 503 and close), then the request
//! line read here within the header timeout (414 when too long, 505 for any version but HTTP/1.0 and 1.1,
//! which hyper would answer 400), then hyper with the head-size, header-count and header-timeout limits.
//! Nothing a client sends is buffered beyond those limits, so no request can make the process allocate
//! what it declares.
//!
//! A client that does not read cannot keep its slot either: every write must make progress within the
//! write timeout (each write, not the whole response, so that an event stream lives as long as its
//! client reads), and a client that sends requests ahead of the answers it has not taken gets at most
//! `max_pipelined` of them answered before the connection is closed.

use std::convert::Infallible;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::task::{ready, Context, Poll};
use std::time::Duration;

use axum::http::{header, HeaderValue};
use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{watch, Semaphore};
use tokio::time::Sleep;
use tower::ServiceExt as _;

/// The limits every connection gets (from `[feed]`).
#[derive(Debug, Clone)]
pub struct Limits {
    pub max_connections: usize,
    pub max_event_streams: usize,
    pub header_timeout: Duration,
    pub body_timeout: Duration,
    pub max_header_bytes: usize,
    pub max_headers: usize,
    pub max_url_bytes: usize,
    pub max_body_bytes: usize,
    /// How long one write to a client may wait for it to read before the connection is closed.
    pub write_timeout: Duration,
    /// Requests a client may send ahead of the answer it waits for; the answer to the last one closes
    /// the connection.
    pub max_pipelined: usize,
    /// Host names answered besides IP addresses and localhost (`feed.hosts`; DNS rebinding).
    pub hosts: Vec<String>,
}

/// How long a stop waits for the requests in flight (docs/FEED.md: "5 s at most").
pub const DRAIN: Duration = Duration::from_secs(5);

impl Limits {
    pub fn from_config(f: &haulmon_core::config::Feed) -> Limits {
        Limits {
            max_connections: f.max_connections,
            max_event_streams: f.max_event_streams,
            header_timeout: Duration::from_secs_f64(f.header_timeout_s),
            body_timeout: Duration::from_secs_f64(f.body_timeout_s),
            max_header_bytes: f.max_header_bytes,
            max_headers: f.max_headers,
            max_url_bytes: f.max_url_bytes,
            max_body_bytes: f.max_body_bytes,
            write_timeout: Duration::from_secs_f64(f.write_timeout_s),
            max_pipelined: f.max_pipelined,
            hosts: f.hosts.clone(),
        }
    }
}

/// A response hyper never sees: written straight to the socket before closing it, with the headers
/// every answer of the feed carries (routes::answer_headers).
fn plain(status: &str, message: &str) -> Vec<u8> {
    let body = format!("{{\"error\":\"{message}\"}}");
    format!(
        "HTTP/1.1 {status}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\
         Content-Security-Policy: {}\r\nX-Frame-Options: DENY\r\nX-Content-Type-Options: nosniff\r\n\
         Cache-Control: no-store\r\nConnection: close\r\n\r\n{body}",
        body.len(),
        crate::routes::CONTENT_SECURITY_POLICY,
    )
    .into_bytes()
}

/// How long a closing connection reads and drops what its client still sends, at most, and how much.
const LINGER: Duration = Duration::from_secs(1);
const LINGER_BYTES: usize = 1 << 20;

/// Answer and close without hyper, with a lingering close: the rest of what the client sent is read and
/// dropped for a moment first, as closing with unread data would reset the connection, and the client
/// could lose the answer.
async fn refuse(mut stream: TcpStream, status: &str, message: &str) {
    let linger = async {
        stream.write_all(&plain(status, message)).await?;
        stream.shutdown().await?;
        let mut sink = [0u8; 8192];
        let mut left = LINGER_BYTES;
        while left > 0 {
            match stream.read(&mut sink).await? {
                0 => break,
                n => left -= n.min(left),
            }
        }
        Ok::<(), io::Error>(())
    };
    let _ = tokio::time::timeout(LINGER, linger).await;
}

/// What a connection's socket and its requests share: the pipelining count.
#[derive(Default)]
struct Pipeline {
    /// Requests read since the client last had nothing more waiting to be read (a read that found
    /// nothing): the first is the one it waits on, the others were sent ahead of its answer.
    requests: AtomicUsize,
    /// The bound was reached: the connection closes after this answer, lingering.
    closing: AtomicBool,
}

impl Pipeline {
    /// Count a request; true when it is the last this connection answers (`max_pipelined` ahead).
    fn take(&self, max_pipelined: usize) -> bool {
        let n = self.requests.fetch_add(1, Ordering::Relaxed) + 1;
        let last = n > max_pipelined;
        if last {
            self.closing.store(true, Ordering::Relaxed);
        }
        last
    }
}

/// A connection's socket as hyper sees it: the bytes already read from it put back in front, for hyper
/// to parse; every write bounded by the write timeout; reads that find nothing reset the pipelining
/// count; and a lingering close once the pipelining bound closed the connection.
struct Socket {
    prefix: Vec<u8>,
    at: usize,
    inner: TcpStream,
    write_timeout: Duration,
    /// Runs while a write waits for the client to read (armed), from the first write that could not go
    /// on: any progress disarms it, its end fails the write. Reused from stall to stall.
    stall: Option<Pin<Box<Sleep>>>,
    armed: bool,
    pipeline: Arc<Pipeline>,
    /// During a lingering close: its deadline and the bytes dropped so far.
    linger: Option<(Pin<Box<Sleep>>, usize)>,
}

impl Socket {
    fn new(
        prefix: Vec<u8>,
        inner: TcpStream,
        write_timeout: Duration,
        pipeline: Arc<Pipeline>,
    ) -> Self {
        Socket {
            prefix,
            at: 0,
            inner,
            write_timeout,
            stall: None,
            armed: false,
            pipeline,
            linger: None,
        }
    }

    /// A write's outcome under the write timeout: progress disarms the timer; waiting arms it (once per
    /// stall) and fails the write when it runs out.
    fn timed<T>(
        &mut self,
        cx: &mut Context<'_>,
        written: Poll<io::Result<T>>,
    ) -> Poll<io::Result<T>> {
        if written.is_ready() {
            self.armed = false;
            return written;
        }
        let deadline = tokio::time::Instant::now() + self.write_timeout;
        let stall = self
            .stall
            .get_or_insert_with(|| Box::pin(tokio::time::sleep_until(deadline)));
        if !self.armed {
            stall.as_mut().reset(deadline);
            self.armed = true;
        }
        ready!(stall.as_mut().poll(cx));
        Poll::Ready(Err(io::Error::new(
            io::ErrorKind::TimedOut,
            "the client read nothing within feed.write_timeout_s",
        )))
    }
}

impl AsyncRead for Socket {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        if self.at < self.prefix.len() {
            let n = (self.prefix.len() - self.at).min(buf.remaining());
            let at = self.at;
            buf.put_slice(&self.prefix[at..at + n]);
            self.at += n;
            return Poll::Ready(Ok(()));
        }
        let read = Pin::new(&mut self.inner).poll_read(cx, buf);
        if read.is_pending() {
            // Nothing more sent: the client waits for its answers (or sends slowly), it does not
            // pipeline.
            self.pipeline.requests.store(0, Ordering::Relaxed);
        }
        read
    }
}

impl AsyncWrite for Socket {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let written = Pin::new(&mut self.inner).poll_write(cx, buf);
        self.timed(cx, written)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }
    /// Shut the write side; after the pipelining bound, linger: read and drop what the client still
    /// sends (LINGER and LINGER_BYTES at most), so that the close does not reset the connection under
    /// the answers it has not read yet.
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        if !self.pipeline.closing.load(Ordering::Relaxed) {
            return Pin::new(&mut self.inner).poll_shutdown(cx);
        }
        if self.linger.is_none() {
            ready!(Pin::new(&mut self.inner).poll_shutdown(cx))?;
            self.linger = Some((Box::pin(tokio::time::sleep(LINGER)), 0));
        }
        let this = &mut *self;
        let (deadline, dropped) = this.linger.as_mut().expect("set above");
        if deadline.as_mut().poll(cx).is_ready() {
            return Poll::Ready(Ok(()));
        }
        let mut sink = [0u8; 8192];
        loop {
            let mut buf = ReadBuf::new(&mut sink);
            match ready!(Pin::new(&mut this.inner).poll_read(cx, &mut buf)) {
                Ok(()) if !buf.filled().is_empty() && *dropped < LINGER_BYTES => {
                    *dropped += buf.filled().len();
                }
                // The client closed, failed, or sent too much: done.
                _ => return Poll::Ready(Ok(())),
            }
        }
    }
    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let written = Pin::new(&mut self.inner).poll_write_vectored(cx, bufs);
        self.timed(cx, written)
    }
    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

/// What the first request line allows.
#[derive(Debug, PartialEq)]
enum FirstLine {
    Http1,
    /// Answer this and close.
    Refuse(&'static str, &'static str),
    /// The client closed or sent nothing in time.
    Gone,
}

/// Judge a complete request line (without CRLF).
fn judge(line: &[u8], max_url: usize) -> FirstLine {
    let mut parts = line.split(|&b| b == b' ').filter(|p| !p.is_empty());
    let (_method, target, version) = (parts.next(), parts.next(), parts.next());
    match (target, version) {
        (Some(t), _) if t.len() > max_url => {
            FirstLine::Refuse("414 URI Too Long", "request target too long")
        }
        (Some(_), Some(b"HTTP/1.1" | b"HTTP/1.0")) => FirstLine::Http1,
        (Some(_), Some(v)) if v.starts_with(b"HTTP/") => FirstLine::Refuse(
            "505 HTTP Version Not Supported",
            "only HTTP/1.0 and HTTP/1.1 are served",
        ),
        _ => FirstLine::Refuse("400 Bad Request", "malformed request line"),
    }
}

/// Read up to the end of the first request line (the method, the target and the version), until the
/// header timeout or a stop, whichever comes first: a client that sends nothing holds up neither.
async fn first_line(
    stream: &mut TcpStream,
    limits: &Limits,
    shutdown: &mut watch::Receiver<bool>,
) -> (FirstLine, Vec<u8>) {
    // Method, two spaces, "HTTP/1.1", CRLF: a target at the limit fits.
    let cap = limits.max_url_bytes + 64;
    let mut buf = Vec::with_capacity(1024);
    let read = async {
        let mut chunk = [0u8; 2048];
        loop {
            if let Some(end) = buf.windows(2).position(|w| w == b"\r\n") {
                return judge(&buf[..end], limits.max_url_bytes);
            }
            if buf.len() > cap {
                return FirstLine::Refuse("414 URI Too Long", "request target too long");
            }
            match stream.read(&mut chunk).await {
                Ok(0) | Err(_) => return FirstLine::Gone,
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
            }
        }
    };
    let verdict = tokio::select! {
        v = tokio::time::timeout(limits.header_timeout, read) => v.unwrap_or(FirstLine::Gone),
        _ = stopped(shutdown) => FirstLine::Gone,
    };
    (verdict, buf)
}

async fn connection(
    mut stream: TcpStream,
    app: Router,
    limits: Arc<Limits>,
    mut shutdown: watch::Receiver<bool>,
) {
    let (verdict, prefix) = first_line(&mut stream, &limits, &mut shutdown).await;
    match verdict {
        FirstLine::Http1 => {}
        FirstLine::Gone => return,
        FirstLine::Refuse(status, message) => return refuse(stream, status, message).await,
    }
    let pipeline = Arc::new(Pipeline::default());
    let io = TokioIo::new(Socket::new(
        prefix,
        stream,
        limits.write_timeout,
        pipeline.clone(),
    ));
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout)
        .max_headers(limits.max_headers)
        .max_header_size(limits.max_header_bytes)
        .keep_alive(true);
    let max_pipelined = limits.max_pipelined;
    let service = hyper::service::service_fn(move |req: hyper::Request<hyper::body::Incoming>| {
        let last = pipeline.take(max_pipelined);
        let answer = app.clone().oneshot(req);
        async move {
            let Ok(mut response) = answer.await;
            if last {
                response
                    .headers_mut()
                    .insert(header::CONNECTION, HeaderValue::from_static("close"));
            }
            Ok::<_, Infallible>(response)
        }
    });
    let conn = http.serve_connection(io, service);
    let mut conn = std::pin::pin!(conn);
    tokio::select! {
        _ = conn.as_mut() => {}
        _ = stopped(&mut shutdown) => {
            // Finish the request in flight, take no new one: hyper closes an idle keep-alive
            // connection at once; one whose head or body is still arriving gets DRAIN.
            conn.as_mut().graceful_shutdown();
            let _ = tokio::time::timeout(DRAIN, conn).await;
        }
    }
}

/// Resolves when the stop flag turns true (or its sender is gone).
pub async fn stopped(flag: &mut watch::Receiver<bool>) {
    let _ = flag.wait_for(|stop| *stop).await;
}

/// Serve `app` on `listener` until `shutdown` turns true; then stop accepting and let open requests
/// finish (5 s at most; event streams end at once).
pub async fn run(
    listener: TcpListener,
    app: Router,
    limits: Limits,
    mut shutdown: watch::Receiver<bool>,
) {
    let limits = Arc::new(limits);
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = stopped(&mut shutdown) => break,
        };
        let stream = match accepted {
            Ok((s, _)) => s,
            Err(e) => {
                // Out of file descriptors (or a connection reset before accept): wait instead of spinning.
                tracing::warn!("feed: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        match slots.clone().try_acquire_owned() {
            Ok(permit) => {
                let (app, limits, shutdown) = (app.clone(), limits.clone(), shutdown.clone());
                tokio::spawn(async move {
                    connection(stream, app, limits, shutdown).await;
                    drop(permit);
                });
            }
            Err(_) => {
                tokio::spawn(refuse(
                    stream,
                    "503 Service Unavailable",
                    "too many connections",
                ));
            }
        }
    }
    // Drain: every connection gives its permit back when done (each has DRAIN from the same stop).
    let all = limits.max_connections as u32;
    let _ = tokio::time::timeout(DRAIN, slots.acquire_many(all)).await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_lines_are_judged_before_hyper() {
        assert_eq!(judge(b"GET / HTTP/1.1", 10), FirstLine::Http1);
        assert_eq!(judge(b"GET /api HTTP/1.0", 10), FirstLine::Http1);
        assert!(
            matches!(judge(b"GET / HTTP/2.0", 10), FirstLine::Refuse(s, _) if s.starts_with("505"))
        );
        assert!(
            matches!(judge(b"PRI * HTTP/2.0", 10), FirstLine::Refuse(s, _) if s.starts_with("505"))
        );
        assert!(
            matches!(judge(b"GET /01234567890 HTTP/1.1", 10), FirstLine::Refuse(s, _) if s.starts_with("414"))
        );
        assert!(matches!(judge(b"hello", 10), FirstLine::Refuse(s, _) if s.starts_with("400")));
    }
}
