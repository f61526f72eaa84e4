//! The view's HTTP server: an accept thread and one thread per connection, at most
//! `max_clients` of them, all at reduced CPU priority. One request per connection, GET or
//! HEAD only; nothing served changes anything.
//!
//! Requests are parsed with `httparse`; the server around it is written here because the
//! thread-based server crates (tiny_http and what builds on it) neither bound the request
//! head nor time out a client that sends it slowly, and start a thread for every connection
//! without a limit, so a handful of slow clients could pin threads and memory for ever. Here
//! the head must arrive within [`HEAD_TIMEOUT`] and [`MAX_HEAD`] bytes, and a client that
//! stops reading is dropped after [`WRITE_TIMEOUT`].
//!
//! | path | what |
//! | --- | --- |
//! | `/` | the live page (no external assets) |
//! | `/stream.mjpg` | multipart MJPEG of the overlay at `stream_fps` |
//! | `/snapshot.jpg`, `/snapshot.png` | the overlay as JPEG; the raw grey frame as PNG |
//! | `/result.json` | the newest result, as a line of `--json` |
//! | `/metrics` | Prometheus text format |
//! | `/healthz` | 200 when frames flow and the link is up, else 503 and the reasons |

use crate::view::picture::{gray_png, Pictures};
use crate::view::{metrics, Board, HttpConfig};
use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest request head (request line and headers) accepted.
pub const MAX_HEAD: usize = 8 * 1024;
/// Most headers in a request.
const MAX_HEADERS: usize = 32;
/// Time a client has to send the whole request head.
pub const HEAD_TIMEOUT: Duration = Duration::from_secs(5);
/// A client that accepts no bytes for this long is dropped.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(10);
/// Niceness of the view's threads: the detection workers always come first.
const NICENESS: libc::c_int = 10;

const PAGE: &str = include_str!("page.html");

/// What every connection thread shares.
struct Context {
    board: Arc<Board>,
    pictures: Pictures,
    token: Option<String>,
    frame_interval: Duration,
    stop: AtomicBool,
}

/// The running server; dropping it stops accepting and ends the streams.
pub struct Server {
    addr: SocketAddr,
    context: Arc<Context>,
    accept: Option<JoinHandle<()>>,
}

impl Server {
    pub fn start(
        addr: SocketAddr,
        config: &HttpConfig,
        board: Arc<Board>,
    ) -> anyhow::Result<Server> {
        let listener = TcpListener::bind(addr).map_err(|e| {
            crate::input_error(format!("key `http.listen`: cannot listen on {addr}: {e}"))
        })?;
        let addr = listener.local_addr()?;
        let context = Arc::new(Context {
            board,
            pictures: Pictures::default(),
            token: config.required_token(),
            frame_interval: Duration::from_secs_f64(1.0 / config.stream_fps),
            stop: AtomicBool::new(false),
        });
        let max_clients = config.max_clients;
        let accept = {
            let context = context.clone();
            std::thread::Builder::new()
                .name("view-accept".into())
                .spawn(move || accept_loop(listener, context, max_clients))?
        };
        Ok(Server {
            addr,
            context,
            accept: Some(accept),
        })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.context.stop.store(true, Ordering::SeqCst);
        // accept() has no timeout: a connection of our own wakes it to see the stop flag.
        let mut wake = self.addr;
        if wake.ip().is_unspecified() {
            wake.set_ip(match wake.ip() {
                IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::LOCALHOST),
                IpAddr::V6(_) => IpAddr::V6(Ipv6Addr::LOCALHOST),
            });
        }
        let _ = TcpStream::connect_timeout(&wake, Duration::from_secs(1));
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

fn lower_priority() {
    // SCHED_IDLE: a client thread runs only on CPU the pipeline leaves idle, so encoding
    // pictures cannot take time from detection even when both cores are busy (a niceness of
    // NICENESS still took ~10 % of a core from it: 1–2 % of frames dropped at 60 frames/s
    // of 1080p on two cores with clients attached). Where the policy is refused (a seccomp
    // filter), the niceness is the fallback.
    // SAFETY: the param is a valid pointer for the call; gettid and setpriority take no
    // pointers; on Linux pid 0 / PRIO_PROCESS with a thread id act on this one thread.
    unsafe {
        let param = libc::sched_param { sched_priority: 0 };
        if libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) != 0 {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            libc::setpriority(libc::PRIO_PROCESS as _, tid, NICENESS);
        }
    }
}

/// Gives the client slot back however the connection thread ends.
struct Slot(Arc<Context>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.board.view.clients.fetch_sub(1, Ordering::SeqCst);
    }
}

fn accept_loop(listener: TcpListener, context: Arc<Context>, max_clients: usize) {
    lower_priority();
    for stream in listener.incoming() {
        if context.stop.load(Ordering::SeqCst) {
            break;
        }
        let mut stream = match stream {
            Ok(s) => s,
            Err(e) => {
                // Out of file descriptors and the like: wait instead of spinning.
                log::warn!("view: accept failed: {e}");
                std::thread::sleep(Duration::from_millis(100));
                continue;
            }
        };
        let counters = &context.board.view;
        if counters.clients.fetch_add(1, Ordering::SeqCst) >= max_clients {
            counters.clients.fetch_sub(1, Ordering::SeqCst);
            counters.rejected.fetch_add(1, Ordering::Relaxed);
            let _ = stream.set_write_timeout(Some(Duration::from_millis(200)));
            let _ = respond(
                &mut stream,
                false,
                "503 Service Unavailable",
                "text/plain",
                &[("Retry-After", "5")],
                format!("too many clients (max_clients = {max_clients})\n").as_bytes(),
            );
            continue;
        }
        let slot = Slot(context.clone());
        let spawned = std::thread::Builder::new()
            .name("view-client".into())
            .spawn(move || {
                lower_priority();
                serve(stream, &slot.0);
            });
        if let Err(e) = spawned {
            log::warn!("view: cannot start a client thread: {e}");
        }
    }
}

/// The parts of a request the view looks at.
#[derive(Debug)]
struct Request {
    head_only: bool,
    path: String,
    query: String,
    authorization: Option<String>,
}

/// Why a request head was not accepted: the status to answer, or `None` to just close.
type Refusal = Option<&'static str>;

fn read_request(stream: &mut TcpStream) -> Result<Request, Refusal> {
    let deadline = Instant::now() + HEAD_TIMEOUT;
    let mut buf = vec![0u8; MAX_HEAD];
    let mut filled = 0;
    loop {
        // The deadline is for the whole head: a client sending a byte now and then does not
        // get a fresh timeout per byte.
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(Some("408 Request Timeout"));
        }
        stream.set_read_timeout(Some(left)).map_err(|_| None)?;
        match stream.read(&mut buf[filled..]) {
            Ok(0) => return Err(None),
            Ok(n) => filled += n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                return Err(Some("408 Request Timeout"))
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(_) => return Err(None),
        }
        let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
        let mut parsed = httparse::Request::new(&mut headers);
        match parsed.parse(&buf[..filled]) {
            Ok(httparse::Status::Complete(_)) => {
                let method = parsed.method.unwrap_or_default();
                if method != "GET" && method != "HEAD" {
                    return Err(Some("405 Method Not Allowed"));
                }
                let target = parsed.path.unwrap_or_default();
                let (path, query) = target.split_once('?').unwrap_or((target, ""));
                let authorization = parsed
                    .headers
                    .iter()
                    .find(|h| h.name.eq_ignore_ascii_case("authorization"))
                    .and_then(|h| std::str::from_utf8(h.value).ok())
                    .map(str::to_string);
                return Ok(Request {
                    head_only: method == "HEAD",
                    path: path.to_string(),
                    query: query.to_string(),
                    authorization,
                });
            }
            Ok(httparse::Status::Partial) if filled == buf.len() => {
                return Err(Some("431 Request Header Fields Too Large"))
            }
            Ok(httparse::Status::Partial) => {}
            Err(httparse::Error::TooManyHeaders) => {
                return Err(Some("431 Request Header Fields Too Large"))
            }
            Err(_) => return Err(Some("400 Bad Request")),
        }
    }
}

/// Compares without an early exit, so the time taken does not tell how much of a guess
/// was right.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

fn authorised(request: &Request, token: &str) -> bool {
    let from_header = request
        .authorization
        .as_deref()
        .and_then(|h| h.strip_prefix("Bearer "))
        .map(str::trim);
    let from_query = request
        .query
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="));
    [from_header, from_query]
        .into_iter()
        .flatten()
        .any(|t| same_secret(t.as_bytes(), token.as_bytes()))
}

fn respond(
    stream: &mut TcpStream,
    head_only: bool,
    status: &str,
    content_type: &str,
    extra: &[(&str, &str)],
    body: &[u8],
) -> std::io::Result<()> {
    let mut head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n",
        body.len()
    );
    for (k, v) in extra {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes())?;
    if !head_only {
        stream.write_all(body)?;
    }
    stream.flush()
}

fn serve(mut stream: TcpStream, context: &Context) {
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let _ = stream.set_nodelay(true);
    let request = match read_request(&mut stream) {
        Ok(r) => r,
        Err(Some(status)) => {
            let allow: &[(&str, &str)] = if status.starts_with("405") {
                &[("Allow", "GET, HEAD")]
            } else {
                &[]
            };
            let _ = respond(
                &mut stream,
                false,
                status,
                "text/plain",
                allow,
                format!("{status}\n").as_bytes(),
            );
            return;
        }
        Err(None) => return,
    };
    if let Some(token) = &context.token {
        if !authorised(&request, token) {
            let _ = respond(
                &mut stream,
                request.head_only,
                "401 Unauthorized",
                "text/plain",
                &[("WWW-Authenticate", "Bearer")],
                b"a token is required: header `Authorization: Bearer TOKEN` or `?token=TOKEN`\n",
            );
            return;
        }
    }
    let _ = route(&mut stream, &request, context);
}

fn route(stream: &mut TcpStream, request: &Request, context: &Context) -> std::io::Result<()> {
    let board = &context.board;
    let head = request.head_only;
    let no_frame = |stream: &mut TcpStream| {
        respond(
            stream,
            head,
            "503 Service Unavailable",
            "text/plain",
            &[],
            b"no frame yet\n",
        )
    };
    match request.path.as_str() {
        "/" | "/index.html" => respond(
            stream,
            head,
            "200 OK",
            "text/html; charset=utf-8",
            // Everything the page needs is in it: nothing from another origin may load.
            &[(
                "Content-Security-Policy",
                "default-src 'self'; style-src 'unsafe-inline'; script-src 'unsafe-inline'",
            )],
            PAGE.as_bytes(),
        ),
        "/stream.mjpg" => stream_mjpeg(stream, head, context),
        "/snapshot.jpg" => match context.pictures.jpeg(board) {
            Some(p) => respond(stream, head, "200 OK", "image/jpeg", &[], &p.jpeg),
            None => no_frame(stream),
        },
        "/snapshot.png" => match board.frame() {
            Some(f) => respond(stream, head, "200 OK", "image/png", &[], &gray_png(&f)),
            None => no_frame(stream),
        },
        "/result.json" => match board.latest() {
            Some(l) => {
                let line = crate::sink::json::JsonLine {
                    seq: l.seq,
                    timestamp_us: l.timestamp_us,
                    confidence: l.confidence,
                    map_status: l.map_status,
                    map_id: l.map_id,
                    map_version: l.map_version,
                    detection: &l.detection,
                };
                let body = serde_json::to_vec(&line).unwrap_or_default();
                respond(stream, head, "200 OK", "application/json", &[], &body)
            }
            None => respond(
                stream,
                head,
                "503 Service Unavailable",
                "text/plain",
                &[],
                b"no result yet\n",
            ),
        },
        "/metrics" => respond(
            stream,
            head,
            "200 OK",
            "text/plain; version=0.0.4; charset=utf-8",
            &[],
            metrics::render(board).as_bytes(),
        ),
        "/healthz" => match metrics::health(board) {
            None => respond(stream, head, "200 OK", "text/plain", &[], b"ok\n"),
            Some(reasons) => respond(
                stream,
                head,
                "503 Service Unavailable",
                "text/plain",
                &[],
                reasons.as_bytes(),
            ),
        },
        _ => respond(
            stream,
            head,
            "404 Not Found",
            "text/plain",
            &[],
            b"not found; see / for the view\n",
        ),
    }
}

const BOUNDARY: &str = "honeycombd-frame";

/// Sends the newest overlay picture whenever there is a new one, at most `stream_fps` a
/// second, until the client goes or the server stops. A client that cannot keep up gets
/// fewer pictures; one that stops reading is dropped after [`WRITE_TIMEOUT`].
fn stream_mjpeg(stream: &mut TcpStream, head_only: bool, context: &Context) -> std::io::Result<()> {
    let header = format!(
        "HTTP/1.1 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary={BOUNDARY}\r\n\
         Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n"
    );
    stream.write_all(header.as_bytes())?;
    if head_only {
        return stream.flush();
    }
    let mut last_seq = None;
    while !context.stop.load(Ordering::SeqCst) {
        let tick = Instant::now();
        if let Some(p) = context.pictures.jpeg(&context.board) {
            if last_seq != Some(p.seq) {
                let part = format!(
                    "--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n",
                    p.jpeg.len()
                );
                stream.write_all(part.as_bytes())?;
                stream.write_all(&p.jpeg)?;
                stream.write_all(b"\r\n")?;
                stream.flush()?;
                last_seq = Some(p.seq);
            }
        }
        std::thread::sleep(context.frame_interval.saturating_sub(tick.elapsed()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(authorization: Option<&str>, query: &str) -> Request {
        Request {
            head_only: false,
            path: "/".into(),
            query: query.into(),
            authorization: authorization.map(str::to_string),
        }
    }

    #[test]
    fn token_is_taken_from_the_bearer_header_or_the_query() {
        let t = "0123456789abcdef";
        assert!(authorised(&request(Some("Bearer 0123456789abcdef"), ""), t));
        assert!(authorised(&request(None, "a=1&token=0123456789abcdef"), t));
        assert!(!authorised(&request(None, "token=0123456789abcdeF"), t));
        assert!(!authorised(&request(Some("Basic 0123456789abcdef"), ""), t));
        assert!(!authorised(&request(None, "token=0123456789abcde"), t));
        assert!(!authorised(&request(None, ""), t));
    }
}
