//! The server over a real socket, as a page (or another site's page) talks to it: the greeting
//! and frames, bad messages answered with a clear line, access (token, `Host`, `Origin`), the
//! stop on a silent link with its figure, a takeover by a second page, abusive pages closed with
//! a reason and the session free again, the emergency stop over the WebSocket, and neutral when
//! the driving page goes.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use operator_station::{Session, Station, StationSettings, Token, bind, serve};
use sim_harness::scenario::Setup;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

struct Server {
    station: Arc<Station>,
    address: SocketAddr,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl Server {
    async fn start(scenario: &str) -> Self {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../../scenarios/square/{scenario}.ron"));
        let setup = Setup::load(&path).expect("scenario");
        let session = Session::new(setup, path.parent().expect("folder")).expect("session");
        let station = Station::new(
            session,
            std::env::temp_dir().join(format!("operator-station-server-{}", std::process::id())),
            StationSettings::default(),
            Token::random().expect("randomness"),
        );
        let (listener, address) = bind("127.0.0.1".parse().expect("ip"), 0)
            .await
            .expect("bind");
        assert!(address.ip().is_loopback());
        let task = tokio::spawn(serve(listener, station.clone()));
        Self {
            station,
            address,
            task,
        }
    }

    fn token(&self) -> String {
        self.station.token().as_str().to_owned()
    }

    /// Connects as the station's own page: the token, `Origin: http://ADDRESS`.
    async fn connect(&self) -> Socket {
        self.try_connect()
            .await
            .unwrap_or_else(|e| panic!("connect: {e}"))
    }

    async fn try_connect(&self) -> Result<Socket, tokio_tungstenite::tungstenite::Error> {
        let url = format!("ws://{}/ws?token={}", self.address, self.token());
        let mut request = url.into_client_request().expect("request");
        request.headers_mut().insert(
            "Origin",
            format!("http://{}", self.address).parse().expect("header"),
        );
        tokio_tungstenite::connect_async(request)
            .await
            .map(|(socket, _)| socket)
    }

    fn stop(self) {
        self.station.shut_down();
        self.task.abort();
    }
}

/// The next JSON message of `kind` (`state`, `error`, ...), skipping others; panics after 30 s.
async fn next_of(socket: &mut Socket, kind: &str) -> serde_json::Value {
    let wait = async {
        loop {
            let message = socket.next().await.expect("open").expect("frame");
            if let Message::Text(text) = message {
                let value: serde_json::Value = serde_json::from_str(&text).expect("JSON");
                if value["type"] == kind {
                    return value;
                }
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(30), wait)
        .await
        .unwrap_or_else(|_| panic!("no `{kind}` message in 30 s"))
}

/// The close frame the server sends (code, reason), skipping other messages; panics after 30 s.
async fn close_of(socket: &mut Socket) -> (u16, String) {
    let wait = async {
        loop {
            match socket.next().await {
                Some(Ok(Message::Close(Some(frame)))) => {
                    return (u16::from(frame.code), frame.reason.to_string());
                }
                Some(Ok(Message::Close(None))) => return (0, String::new()),
                Some(Ok(_)) => {}
                other => panic!("the connection ended without a close frame: {other:?}"),
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(30), wait)
        .await
        .expect("a close frame in 30 s")
}

/// The next `notice` whose message starts with `prefix`.
async fn notice_starting(socket: &mut Socket, prefix: &str) -> String {
    loop {
        let notice = next_of(socket, "notice").await;
        let message = notice["message"].as_str().unwrap_or_default().to_owned();
        if message.starts_with(prefix) {
            return message;
        }
    }
}

async fn send(socket: &mut Socket, text: &str) {
    socket
        .send(Message::Text(text.to_owned().into()))
        .await
        .expect("send");
}

const RELEASE: &str = r#"{"type":"release"}"#;
const FULL_RIGHT: &str = r#"{"type":"input","x":1,"z":0,"pitch":0}"#;

/// One HTTP/1.1 request over a plain socket; the status code, the headers and the body.
async fn http(address: SocketAddr, request: &str) -> (u16, String, String) {
    let mut stream = tokio::net::TcpStream::connect(address)
        .await
        .expect("connect");
    stream.write_all(request.as_bytes()).await.expect("request");
    let mut bytes = Vec::new();
    let read = async {
        let mut buffer = [0u8; 4096];
        loop {
            let n = stream.read(&mut buffer).await.unwrap_or(0);
            if n == 0 {
                break;
            }
            bytes.extend_from_slice(&buffer[..n]);
            let text = String::from_utf8_lossy(&bytes).into_owned();
            if let Some(end) = text.find("\r\n\r\n") {
                let head = &text[..end];
                let length = head
                    .lines()
                    .find_map(|l| {
                        l.to_ascii_lowercase()
                            .strip_prefix("content-length:")
                            .map(|v| v.trim().parse::<usize>().unwrap_or(0))
                    })
                    .unwrap_or(0);
                if head.contains(" 101 ") || text.len() >= end + 4 + length {
                    break;
                }
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(10), read)
        .await
        .expect("an answer in 10 s");
    let text = String::from_utf8_lossy(&bytes).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let code = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (code, head.to_owned(), body.to_owned())
}

fn get(path: &str, host: &str) -> String {
    format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n")
}

fn upgrade(path: &str, host: &str, origin: Option<&str>) -> String {
    let origin = origin
        .map(|o| format!("Origin: {o}\r\n"))
        .unwrap_or_default();
    format!(
        "GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n{origin}\r\n"
    )
}

/// A refusal: HTTP 403 with one line.
fn assert_refused((code, head, body): &(u16, String, String), says: &str) {
    assert_eq!(*code, 403, "{head}\n{body}");
    assert_eq!(body.trim_end().lines().count(), 1, "{body}");
    assert!(body.contains(says), "{body} does not say {says:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_page_drives_bad_messages_are_answered_and_leaving_means_neutral() {
    let server = Server::start("nominal").await;
    let station = server.station.clone();
    let mut first = server.connect().await;
    let hello = next_of(&mut first, "hello").await;
    assert_eq!(hello["scenario"], "nominal");
    assert_eq!(hello["l_min"].as_array().map(Vec::len), Some(4));
    assert_eq!(hello["link_timeout_s"], 0.2);
    next_of(&mut first, "state").await;
    assert!(station.is_driven());

    // A bad message: a clear line back, and the simulation goes on.
    send(&mut first, r#"{"type":"input","x":0.2,"z":null,"pitch":0}"#).await;
    let error = next_of(&mut first, "error").await;
    assert!(
        error["message"]
            .as_str()
            .is_some_and(|m| m.contains("field `z` = null")),
        "{error}"
    );
    send(&mut first, "{{{").await;
    let error = next_of(&mut first, "error").await;
    assert!(
        error["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("bad message: not a JSON message")),
        "{error}"
    );

    // A new connection drives only after a neutral command: the first deflection is refused
    // with one line, the command stays neutral.
    send(&mut first, r#"{"type":"input","x":0.5,"z":0,"pitch":0}"#).await;
    let error = next_of(&mut first, "error").await;
    assert!(
        error["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("not driving")),
        "{error}"
    );
    assert_eq!(station.session().command(), [0.0; 3]);

    // Driving: release, then the frames carry the command held.
    send(&mut first, RELEASE).await;
    send(&mut first, r#"{"type":"input","x":0.5,"z":0,"pitch":0}"#).await;
    let driven = loop {
        let frame = next_of(&mut first, "state").await;
        if frame["command"][0].as_f64() == Some(0.05) {
            break frame;
        }
    };
    assert!(driven["t"].as_f64().is_some_and(|t| t > 0.0));
    assert_eq!(station.session().command(), [0.05, 0.0, 0.0]);

    // The page goes without a word: neutral, and the next page may drive.
    drop(first);
    let released = async {
        while station.is_driven() || station.session().command() != [0.0; 3] {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    tokio::time::timeout(Duration::from_secs(10), released)
        .await
        .expect("neutral within 10 s of the page going");
    let mut third = server.connect().await;
    next_of(&mut third, "hello").await;
    let frame = next_of(&mut third, "state").await;
    assert_eq!(frame["command"], serde_json::json!([0.0, 0.0, 0.0]));
    server.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_the_token_from_another_origin_or_under_another_host_nothing_connects() {
    let server = Server::start("nominal").await;
    let station = server.station.clone();
    let address = server.address.to_string();
    let token = server.token();
    let page = format!("/?token={token}");
    let ws = format!("/ws?token={token}");
    let origin = format!("http://{address}");
    let wrong = "0".repeat(token.len());

    // The page: with the token it is served, with its guards; without it, or with another, a
    // one-line 403; under another Host too (DNS rebinding).
    let (code, head, body) = http(server.address, &get(&page, &address)).await;
    assert_eq!(code, 200, "{head}");
    assert!(body.contains("operator.js"), "{body}");
    let head = head.to_ascii_lowercase();
    assert!(
        head.contains("content-security-policy: default-src 'none'"),
        "{head}"
    );
    assert!(head.contains("frame-ancestors 'none'"), "{head}");
    assert!(head.contains("cache-control: no-store"), "{head}");
    let (code, _, _) = http(
        server.address,
        &get(&page, &format!("localhost:{}", server.address.port())),
    )
    .await;
    assert_eq!(code, 200, "localhost with the bound port is this machine");
    assert_refused(&http(server.address, &get("/", &address)).await, "no token");
    assert_refused(
        &http(server.address, &get(&format!("/?token={wrong}"), &address)).await,
        "wrong token",
    );
    assert_refused(
        &http(
            server.address,
            &get(&format!("/?token={}", &token[..8]), &address),
        )
        .await,
        "wrong token",
    );
    let rebound = format!("attacker.example:{}", server.address.port());
    assert_refused(
        &http(server.address, &get(&page, &rebound)).await,
        "attacker.example",
    );
    assert_refused(
        &http(server.address, &get("/operator.js", &rebound)).await,
        "Host",
    );
    // The script, the style and the icon need no token (they hold no secret); the old icon
    // path is answered with no content, so a browser logs no error.
    for asset in ["/operator.js", "/operator.css", "/favicon.svg"] {
        let (code, _, body) = http(server.address, &get(asset, &address)).await;
        assert_eq!(code, 200, "{asset}");
        assert!(!body.is_empty(), "{asset}");
    }
    assert_eq!(
        http(server.address, &get("/favicon.ico", &address)).await.0,
        204
    );

    // The WebSocket: refused with one line before any upgrade, for each missing piece.
    assert_refused(
        &http(server.address, &upgrade("/ws", &address, Some(&origin))).await,
        "no token",
    );
    assert_refused(
        &http(
            server.address,
            &upgrade(&format!("/ws?token={wrong}"), &address, Some(&origin)),
        )
        .await,
        "wrong token",
    );
    assert_refused(
        &http(
            server.address,
            &upgrade(&ws, &address, Some("http://attacker.example")),
        )
        .await,
        "attacker.example",
    );
    assert_refused(
        &http(server.address, &upgrade(&ws, &address, None)).await,
        "no Origin",
    );
    assert_refused(
        &http(
            server.address,
            &upgrade(&ws, &rebound, Some(&format!("http://{rebound}"))),
        )
        .await,
        "attacker.example",
    );
    // Nothing connected, nothing moves.
    assert!(!station.is_driven());
    assert_eq!(station.session().command(), [0.0; 3]);
    // A client library's handshake gets the 403 too.
    let refused =
        tokio_tungstenite::connect_async(format!("ws://{address}/ws?token={wrong}")).await;
    match refused {
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
            assert_eq!(response.status().as_u16(), 403);
        }
        other => panic!("a wrong token was not refused: {:?}", other.map(|_| ())),
    }
    // The control: everything right is an upgrade.
    let (code, head, _) = http(server.address, &upgrade(&ws, &address, Some(&origin))).await;
    assert_eq!(code, 101, "{head}");
    server.stop();
}

/// The tool's (x, z) of a state frame \[m\].
fn xz(frame: &serde_json::Value) -> [f64; 2] {
    [
        frame["pose"][0].as_f64().expect("x"),
        frame["pose"][1].as_f64().expect("z"),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_page_at_full_stick_stops_the_tool_within_half_a_second_and_40_mm() {
    let server = Server::start("nominal").await;
    let station = server.station.clone();
    let mut page = server.connect().await;
    next_of(&mut page, "hello").await;
    send(&mut page, RELEASE).await;
    // Full right, sent every 40 ms as the page does while a stick is held, for 1.5 s: the
    // command is held the whole time (no link loss between messages). Should this client's own
    // sends stall past the link timeout (a machine loaded by other work), the station rightly
    // goes neutral: that is said, and the drive is tried again (three times at most); a loss
    // without such a stall fails.
    let mut attempt = 0;
    let (latest, held) = loop {
        attempt += 1;
        let mut tick = tokio::time::interval(Duration::from_millis(40));
        let start = Instant::now();
        let (mut last_send, mut gap, mut lost) = (Instant::now(), Duration::ZERO, false);
        let mut latest = serde_json::Value::Null;
        let mut held = 0;
        while start.elapsed() < Duration::from_millis(1500) {
            tokio::select! {
                _ = tick.tick() => {
                    send(&mut page, FULL_RIGHT).await;
                    gap = gap.max(last_send.elapsed());
                    last_send = Instant::now();
                }
                message = page.next() => {
                    if let Some(Ok(Message::Text(text))) = message {
                        let value: serde_json::Value = serde_json::from_str(&text).expect("JSON");
                        lost |= value["type"] == "link_lost";
                        if value["type"] == "state" {
                            if value["command"][0].as_f64() == Some(0.1) {
                                held += 1;
                            }
                            latest = value;
                        }
                    }
                }
            }
        }
        if !lost {
            break (latest, held);
        }
        assert!(
            gap > Duration::from_millis(200),
            "the link was lost though this client sent every {gap:?} at most"
        );
        assert!(attempt < 3, "this client stalled in {attempt} drives");
        eprintln!("this client's sends stalled {gap:?}, longer than the link timeout: again");
        send(&mut page, RELEASE).await;
    };
    assert!(held > 40, "the command was held in only {held} intervals");
    // The page goes silent (a frozen tab, a Wi-Fi drop without a TCP close): the last message
    // went just before `latest` was read.
    send(&mut page, FULL_RIGHT).await;
    let silent_at = Instant::now();
    let last = latest.clone();
    let (t_last, at_last) = (last["t"].as_f64().expect("t"), xz(&last));
    let mut frames = Vec::new();
    let mut lost = None;
    while silent_at.elapsed() < Duration::from_millis(2000) {
        let message = tokio::time::timeout(Duration::from_secs(5), page.next())
            .await
            .expect("frames keep coming");
        if let Some(Ok(Message::Text(text))) = message {
            let value: serde_json::Value = serde_json::from_str(&text).expect("JSON");
            if value["type"] == "link_lost" && lost.is_none() {
                lost = Some((silent_at.elapsed(), value["message"].clone()));
            }
            if value["type"] == "state" {
                frames.push(value);
            }
        }
    }
    let (lost_after, message) = lost.expect("a link_lost message");
    assert!(
        message
            .as_str()
            .is_some_and(|m| m.starts_with("link lost: neutral")),
        "{message}"
    );
    let neutral = frames
        .iter()
        .find(|f| f["command"] == serde_json::json!([0.0, 0.0, 0.0]))
        .expect("a neutral frame");
    assert_eq!(neutral["link_lost"], true);
    let t_neutral = neutral["t"].as_f64().expect("t") - t_last;
    // How far the tool gets from where it was at the last message, and when it stops; the
    // controller then pulls it back onto the reference, which stopped where the command went
    // neutral, and it comes to rest there.
    let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let travels: Vec<f64> = frames.iter().map(|f| dist(xz(f), at_last)).collect();
    let travel = travels.iter().copied().fold(0.0, f64::max);
    // Stopped: from the first interval after which the tool never gets more than 1 mm farther
    // (the browser test, on the noisy scenario, allows 3 mm).
    let stop = (0..frames.len())
        .find(|&i| travels[i..].iter().all(|d| *d <= travels[i] + 0.001))
        .unwrap_or(0);
    let t_stop = frames[stop]["t"].as_f64().expect("t") - t_last;
    let rest = xz(frames.last().expect("frames"));
    let settled = frames
        .iter()
        .rposition(|f| dist(xz(f), rest) > 0.001)
        .map_or(0, |k| k + 1);
    let t_rest = frames[settled.min(frames.len() - 1)]["t"]
        .as_f64()
        .expect("t")
        - t_last;
    let lag = frames
        .iter()
        .map(|f| f["lag_s"].as_f64().unwrap_or(0.0))
        .fold(0.0, f64::max);
    if std::env::var_os("STATION_PROFILE").is_some() {
        for (f, d) in frames.iter().zip(&travels) {
            let t = f["t"].as_f64().unwrap_or(0.0) - t_last;
            eprintln!("{t:.3} s: {:.1} mm, command {}", d * 1e3, f["command"][0]);
        }
    }
    eprintln!(
        "silent page at full stick: neutral {:.0} ms after the last message (the link_lost message {:.0} ms after it on the wall clock); \
         the tool stopped {:.0} ms after the last message, at most {:.1} mm from where it was then, and came to rest {:.1} mm from there \
         (within 1 mm of rest {:.0} ms after the last message); simulation lag at most {:.0} ms",
        t_neutral * 1e3,
        lost_after.as_secs_f64() * 1e3,
        t_stop * 1e3,
        travel * 1e3,
        dist(rest, at_last) * 1e3,
        t_rest * 1e3,
        lag * 1e3
    );
    assert!(
        t_stop < 0.5,
        "the tool stopped {t_stop} s after the last message"
    );
    assert!(
        travel < 0.040,
        "the tool travelled {travel} m after the last message"
    );
    assert!(
        t_rest < 1.0,
        "the tool came to rest only {t_rest} s after the last message"
    );
    assert!(station.link_lost());

    // The link comes back with the stick still deflected: nothing moves, one line says why.
    send(&mut page, FULL_RIGHT).await;
    let error = next_of(&mut page, "error").await;
    assert!(
        error["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("not driving")),
        "{error}"
    );
    for _ in 0..5 {
        send(&mut page, FULL_RIGHT).await;
        let frame = next_of(&mut page, "state").await;
        assert_eq!(frame["command"], serde_json::json!([0.0, 0.0, 0.0]));
    }
    // Let go, then drive: it drives again.
    send(&mut page, RELEASE).await;
    send(&mut page, FULL_RIGHT).await;
    loop {
        let frame = next_of(&mut page, "state").await;
        if frame["command"][0].as_f64() == Some(0.1) {
            assert_eq!(frame["link_lost"], false);
            break;
        }
    }
    server.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_page_with_the_token_takes_over_and_the_first_is_told() {
    let server = Server::start("nominal").await;
    let station = server.station.clone();
    let mut first = server.connect().await;
    next_of(&mut first, "hello").await;
    send(&mut first, RELEASE).await;
    send(&mut first, FULL_RIGHT).await;
    while next_of(&mut first, "state").await["command"][0].as_f64() != Some(0.1) {}

    // The operator's page froze: a new one with the token takes over.
    let mut second = server.connect().await;
    next_of(&mut second, "hello").await;
    let told = next_of(&mut first, "taken_over").await;
    assert!(
        told["message"]
            .as_str()
            .is_some_and(|m| m.contains("took over")),
        "{told}"
    );
    let (code, reason) = close_of(&mut first).await;
    assert_eq!(code, operator_station::server::CLOSE_TAKEN_OVER);
    assert!(reason.contains("taken over"), "{reason}");
    // The takeover is neutral, and the new page drives only after a neutral command.
    assert_eq!(station.session().command(), [0.0; 3]);
    assert!(station.is_driven());
    send(&mut second, FULL_RIGHT).await;
    next_of(&mut second, "error").await;
    assert_eq!(station.session().command(), [0.0; 3]);
    send(&mut second, RELEASE).await;
    send(&mut second, r#"{"type":"input","x":0,"z":1,"pitch":0}"#).await;
    while next_of(&mut second, "state").await["command"][1].as_f64() != Some(0.1) {}
    // The first page's socket is gone; the second still drives.
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(station.is_driven());
    assert_eq!(station.session().command(), [0.0, 0.1, 0.0]);
    server.stop();
}

/// Connects again after a page was closed and returns how long until the new page drove
/// (its hello, a release, a deflection, and a frame carrying it).
async fn drive_again(server: &Server) -> Duration {
    let start = Instant::now();
    let mut page = server.connect().await;
    next_of(&mut page, "hello").await;
    send(&mut page, RELEASE).await;
    send(&mut page, FULL_RIGHT).await;
    while next_of(&mut page, "state").await["command"][0].as_f64() != Some(0.1) {}
    let took = start.elapsed();
    send(&mut page, RELEASE).await;
    let _ = page.close(None).await;
    // The server sees the close.
    let free = async {
        while server.station.is_driven() {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    };
    tokio::time::timeout(Duration::from_secs(10), free)
        .await
        .expect("free after the close");
    took
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_burst_or_an_oversized_frame_closes_that_page_and_frees_the_session_within_a_second() {
    let server = Server::start("nominal").await;
    let station = server.station.clone();

    // 2000 messages at once.
    let mut page = server.connect().await;
    next_of(&mut page, "hello").await;
    send(&mut page, RELEASE).await;
    for _ in 0..2000 {
        page.feed(Message::Text(FULL_RIGHT.into()))
            .await
            .expect("feed");
    }
    page.flush().await.expect("flush");
    let (code, reason) = close_of(&mut page).await;
    let closed = Instant::now();
    assert_eq!(code, operator_station::server::CLOSE_POLICY, "{reason}");
    assert!(
        reason.contains("more than 200 messages at once"),
        "{reason}"
    );
    assert_eq!(station.session().command(), [0.0; 3]);
    let took = drive_again(&server).await;
    let since_close = closed.elapsed();
    eprintln!(
        "burst of 2000: closed with {code} {reason:?}; a new page drove {:.0} ms after the close",
        took.as_secs_f64() * 1e3
    );
    assert!(
        took < Duration::from_secs(1),
        "the session was free again only after {took:?}"
    );
    assert!(since_close > took);

    // Oversized: just over the limit, and far over it.
    // (Over the 1 MiB a frame may have, the WebSocket library refuses it before reading it.)
    for size in [
        operator_station::protocol::MAX_MESSAGE_BYTES + 1,
        512 << 10,
        operator_station::server::MAX_FRAME_BYTES + 1,
    ] {
        let mut page = server.connect().await;
        next_of(&mut page, "hello").await;
        send(&mut page, RELEASE).await;
        send(&mut page, FULL_RIGHT).await;
        let text = format!(r#"{{"type":"save","name":"{}"}}"#, "a".repeat(size));
        let bytes = text.len();
        let _ = page.send(Message::Text(text.into())).await;
        let (code, reason) = close_of(&mut page).await;
        assert_eq!(code, operator_station::server::CLOSE_TOO_BIG, "{reason}");
        let limit = if size > operator_station::server::MAX_FRAME_BYTES {
            "a frame over 1048576 bytes"
        } else {
            "over the 4096 bytes a message may have"
        };
        assert!(reason.contains(limit), "{reason}");
        let took = drive_again(&server).await;
        eprintln!(
            "a message of {bytes} bytes: closed with {code} {reason:?}; a new page drove {:.0} ms later",
            took.as_secs_f64() * 1e3
        );
        assert!(
            took < Duration::from_secs(1),
            "free again only after {took:?}"
        );
    }
    server.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_emergency_stop_over_the_websocket_latches_and_resets_only_in_neutral() {
    let server = Server::start("nominal").await;
    let mut page = server.connect().await;
    next_of(&mut page, "hello").await;
    send(&mut page, RELEASE).await;
    send(&mut page, FULL_RIGHT).await;
    while next_of(&mut page, "state").await["command"][0].as_f64() != Some(0.1) {}
    send(&mut page, r#"{"type":"stop"}"#).await;
    notice_starting(&mut page, "EMERGENCY STOP").await;
    // Zero flow to every valve from the next interval, the supervisor's stop, its own event.
    let mut events = Vec::new();
    let mut stopped = 0;
    while stopped < 25 {
        let frame = next_of(&mut page, "state").await;
        events.extend(frame["events"].as_array().cloned().unwrap_or_default());
        if frame["emergency_stop"] == true && frame["safe_stop"] == true {
            assert_eq!(
                frame["flow_references"],
                serde_json::json!([0.0, 0.0, 0.0, 0.0])
            );
            stopped += 1;
        }
    }
    let events = serde_json::Value::Array(events).to_string();
    assert!(events.contains("EmergencyStop"), "{events}");
    // A deflected stick: the reset is refused and the stop stays.
    send(&mut page, FULL_RIGHT).await;
    send(&mut page, r#"{"type":"reset_stop"}"#).await;
    let error = next_of(&mut page, "error").await;
    assert!(
        error["message"]
            .as_str()
            .is_some_and(|m| m.contains("let go of every input")),
        "{error}"
    );
    assert!(next_of(&mut page, "state").await["emergency_stop"] == true);
    // Neutral: reset, and the latch is gone; the arm does not move by itself.
    send(&mut page, RELEASE).await;
    send(&mut page, r#"{"type":"reset_stop"}"#).await;
    notice_starting(&mut page, "emergency stop reset").await;
    let after = next_of(&mut page, "state").await;
    assert_eq!(after["emergency_stop"], false);
    server.stop();
}

#[test]
fn the_pages_save_and_restart_go_through_the_station() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square/nominal.ron");
    let setup = Setup::load(&path).expect("scenario");
    let session = Session::new(setup, path.parent().expect("folder")).expect("session");
    let dir = std::env::temp_dir().join(format!("operator-station-save-{}", std::process::id()));
    let station = Station::new(
        session,
        dir.clone(),
        StationSettings::default(),
        Token::random().expect("randomness"),
    );
    let handle = |text: &str| operator_station::server::handle(&station, text);
    // Nothing recorded yet: a clear refusal.
    let answer = handle(r#"{"type":"save","name":"empty"}"#).expect("an answer");
    assert!(
        matches!(&answer, operator_station::ServerMessage::Error { message } if message.contains("nothing recorded yet")),
        "{answer:?}"
    );
    assert!(handle(r#"{"type":"input","x":0,"z":1,"pitch":0}"#).is_none());
    for _ in 0..20 {
        station.session().step().expect("step").expect("running");
    }
    let answer = handle(r#"{"type":"save","name":"up"}"#).expect("an answer");
    match answer {
        operator_station::ServerMessage::Saved { path, steps } => {
            assert_eq!(steps, 20);
            assert!(Path::new(&path).is_file(), "{path}");
            let saved = Setup::load(Path::new(&path)).expect("the saved file loads");
            assert_eq!(saved.scenario.steps().expect("steps"), 20);
        }
        other => panic!("{other:?}"),
    }
    let answer = handle(r#"{"type":"restart"}"#).expect("an answer");
    assert!(
        matches!(&answer, operator_station::ServerMessage::Notice { message } if message.starts_with("restarted")),
        "{answer:?}"
    );
    assert_eq!(station.session().time(), 0.0);
    assert_eq!(station.session().command(), [0.0; 3]);
    // An emergency stop pressed through the station survives its restart.
    handle(r#"{"type":"stop"}"#).expect("an answer");
    handle(r#"{"type":"restart"}"#).expect("an answer");
    assert!(station.session().emergency_stopped());
    assert!(station.session().controller_stop_latched());
    let _ = std::fs::remove_dir_all(&dir);
}
