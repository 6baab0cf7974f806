//! A chat-completions endpoint on 127.0.0.1 that misbehaves on purpose: raw HTTP/1.1 over a
//! `TcpListener`, so it can do what a well-behaved server library cannot — hold a request
//! unanswered, trickle a body a byte a second, reset the connection mid-body, send 100 MB, send
//! JSON cut short or with bytes that are not UTF-8. Requests are answered in order from a
//! schedule of [`Fault`]s; a correct answer is the heuristic planner's ([`super::heuristic_completion`]).

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the server does with one request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// A correct answer.
    None,
    /// Reads the request, never answers (holds the connection open until the client gives up).
    NoAnswer,
    /// Headers at once, then the body one byte per second.
    SlowBody,
    /// Headers and half the body, then a TCP reset.
    ResetMidBody,
    /// `429 Too Many Requests` with `Retry-After: 1`.
    RetryAfter,
    /// That HTTP status with an OpenAI-style error body (500, 503).
    Status(u16),
    /// `200` whose JSON body stops half-way.
    TruncatedJson,
    /// `200` whose JSON answer contains bytes that are not UTF-8.
    NonUtf8,
    /// `200` with a 100 MB body.
    Huge,
}

impl Fault {
    /// Every fault class, for tests that go through them all.
    pub const ALL: [Fault; 9] = [
        Fault::NoAnswer,
        Fault::SlowBody,
        Fault::ResetMidBody,
        Fault::RetryAfter,
        Fault::Status(500),
        Fault::Status(503),
        Fault::TruncatedJson,
        Fault::NonUtf8,
        Fault::Huge,
    ];
}

/// The size of [`Fault::Huge`]'s body.
pub const HUGE_BYTES: usize = 100 << 20;

/// A running chaos endpoint; stops when dropped.
pub struct ChaosServer {
    pub base_url: String,
    /// The faults in order, and the request number they start at.
    schedule: Arc<Mutex<(Vec<Fault>, usize)>>,
    /// Requests received so far.
    pub requests: Arc<AtomicUsize>,
    /// Bytes of [`Fault::Huge`] bodies the clients took before hanging up.
    pub huge_bytes_sent: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
}

impl ChaosServer {
    /// Answers request `n` (from 0) with `schedule[n % len]`; an empty schedule answers all
    /// correctly.
    pub fn start(schedule: Vec<Fault>) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1");
        listener.set_nonblocking(true).expect("non-blocking accept");
        let port = listener.local_addr().expect("address").port();
        let schedule = Arc::new(Mutex::new((schedule, 0)));
        let requests = Arc::new(AtomicUsize::new(0));
        let huge = Arc::new(AtomicUsize::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (sched, count, sent, flag) = (
            schedule.clone(),
            requests.clone(),
            huge.clone(),
            stop.clone(),
        );
        std::thread::spawn(move || {
            while !flag.load(Ordering::SeqCst) {
                match listener.accept() {
                    Ok((stream, _)) => {
                        let (sched, count, sent, flag) =
                            (sched.clone(), count.clone(), sent.clone(), flag.clone());
                        std::thread::spawn(move || serve(stream, &sched, &count, &sent, &flag));
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        });
        ChaosServer {
            base_url: format!("http://127.0.0.1:{port}/v1"),
            schedule,
            requests,
            huge_bytes_sent: huge,
            stop,
        }
    }

    /// Replaces the schedule: the next request gets its first fault.
    pub fn set_schedule(&self, schedule: Vec<Fault>) {
        let mut s = self.schedule.lock().expect("schedule");
        // Under the lock `serve` takes to number a request, so no request falls between.
        *s = (schedule, self.requests.load(Ordering::SeqCst));
    }

    /// A backend config file (in `dir`) for this endpoint: `timeout_s`, `max_retries`, a short
    /// backoff, the default response cap.
    pub fn backend_file(
        &self,
        dir: &std::path::Path,
        timeout_s: f64,
        max_retries: u32,
    ) -> std::path::PathBuf {
        let f = dir.join("chaos-backend.toml");
        std::fs::write(
            &f,
            format!(
                "kind = \"remote\"\n[remote]\nflavour = \"openai\"\nbase_url = \"{}\"\nmodel = \"chaos\"\ntimeout_s = {timeout_s}\nmax_retries = {max_retries}\nbackoff_ms = 50\n",
                self.base_url
            ),
        )
        .expect("write the backend file");
        f
    }
}

impl Drop for ChaosServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// The request's body (headers up to the blank line, then `Content-Length` bytes).
fn read_request(s: &mut TcpStream) -> Option<String> {
    s.set_read_timeout(Some(Duration::from_secs(10))).ok()?;
    let mut buf = Vec::new();
    let mut chunk = [0u8; 8192];
    let head_end = loop {
        let n = s.read(&mut chunk).ok()?;
        if n == 0 {
            return None;
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
    };
    let head = String::from_utf8_lossy(&buf[..head_end]).to_ascii_lowercase();
    let len: usize = head
        .lines()
        .find_map(|l| l.strip_prefix("content-length:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0);
    while buf.len() < head_end + len {
        let n = s.read(&mut chunk).ok()?;
        if n == 0 {
            return None;
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    Some(String::from_utf8_lossy(&buf[head_end..head_end + len]).into_owned())
}

fn head(status: u16, reason: &str, len: usize, extra: &str) -> String {
    format!(
        "HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\ncontent-length: {len}\r\nconnection: close\r\n{extra}\r\n"
    )
}

/// Waits while the client keeps the connection open, the server runs and `limit` has not passed.
fn hold(s: &mut TcpStream, stop: &AtomicBool, limit: Duration) {
    let t0 = Instant::now();
    let _ = s.set_read_timeout(Some(Duration::from_millis(100)));
    let mut b = [0u8; 64];
    while !stop.load(Ordering::SeqCst) && t0.elapsed() < limit {
        match s.read(&mut b) {
            Ok(0) => return,
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return,
        }
    }
}

/// Closes `s` with a TCP reset (SO_LINGER 0) instead of an orderly FIN.
fn reset(s: TcpStream) {
    use std::os::fd::AsRawFd;
    let linger = libc::linger {
        l_onoff: 1,
        l_linger: 0,
    };
    // SAFETY: a valid socket descriptor and a correctly sized `linger` option value.
    unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_LINGER,
            &linger as *const libc::linger as *const libc::c_void,
            std::mem::size_of::<libc::linger>() as libc::socklen_t,
        );
    }
    drop(s);
}

fn serve(
    mut s: TcpStream,
    schedule: &Mutex<(Vec<Fault>, usize)>,
    count: &AtomicUsize,
    huge_sent: &AtomicUsize,
    stop: &AtomicBool,
) {
    let _ = s.set_nonblocking(false);
    let Some(body) = read_request(&mut s) else {
        return;
    };
    let fault = {
        let sched = schedule.lock().expect("schedule");
        let n = count.fetch_add(1, Ordering::SeqCst) - sched.1;
        if sched.0.is_empty() {
            Fault::None
        } else {
            sched.0[n % sched.0.len()]
        }
    };
    let good = super::heuristic_completion(&body);
    let _ = s.set_write_timeout(Some(Duration::from_secs(5)));
    match fault {
        Fault::None => {
            let _ = s.write_all(format!("{}{good}", head(200, "OK", good.len(), "")).as_bytes());
        }
        Fault::NoAnswer => hold(&mut s, stop, Duration::from_secs(120)),
        Fault::SlowBody => {
            let _ = s.write_all(head(200, "OK", good.len(), "").as_bytes());
            for b in good.bytes() {
                if stop.load(Ordering::SeqCst) || s.write_all(&[b]).is_err() {
                    return;
                }
                std::thread::sleep(Duration::from_secs(1));
            }
        }
        Fault::ResetMidBody => {
            let _ = s.write_all(head(200, "OK", good.len(), "").as_bytes());
            let _ = s.write_all(&good.as_bytes()[..good.len() / 2]);
            let _ = s.flush();
            std::thread::sleep(Duration::from_millis(50));
            reset(s);
        }
        Fault::RetryAfter => {
            let b = r#"{"error":{"message":"Rate limit reached","type":"rate_limit"}}"#;
            let _ = s.write_all(
                format!(
                    "{}{b}",
                    head(429, "Too Many Requests", b.len(), "retry-after: 1\r\n")
                )
                .as_bytes(),
            );
        }
        Fault::Status(code) => {
            let b = r#"{"error":{"message":"The server is overloaded","type":"server_error"}}"#;
            let _ = s.write_all(format!("{}{b}", head(code, "Error", b.len(), "")).as_bytes());
        }
        Fault::TruncatedJson => {
            let cut = &good[..good.len() / 2];
            let _ = s.write_all(format!("{}{cut}", head(200, "OK", cut.len(), "")).as_bytes());
        }
        Fault::NonUtf8 => {
            // One byte of the answer's text (inside a JSON string) made 0xff.
            let mut bytes = good.clone().into_bytes();
            if let Some(i) = bytes.windows(6).position(|w| w == b"Reason") {
                bytes[i + 2] = 0xff;
            }
            let mut out = head(200, "OK", bytes.len(), "").into_bytes();
            out.extend(bytes);
            let _ = s.write_all(&out);
        }
        Fault::Huge => {
            let _ = s.write_all(head(200, "OK", HUGE_BYTES, "").as_bytes());
            let chunk = vec![b' '; 64 << 10];
            let mut sent = 0;
            while sent < HUGE_BYTES && !stop.load(Ordering::SeqCst) {
                if s.write_all(&chunk).is_err() {
                    break;
                }
                sent += chunk.len();
                huge_sent.fetch_max(sent, Ordering::SeqCst);
            }
        }
    }
}
