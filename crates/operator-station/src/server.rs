//! The web server: axum on 127.0.0.1 (or an address the operator names), the page at `/`
//! (embedded in the binary), the WebSocket at `/ws`, and the simulation thread that steps the
//! session in real time.
//!
//! Access ([`crate::access`]): every request's `Host` must be the bound address; the page and
//! the WebSocket require the session token; the WebSocket's upgrade requires the `Origin` of
//! the page this station served. A refusal is an HTTP 403 with one line, before anything is
//! upgraded, so nothing moves.
//!
//! The simulation runs on a thread of its own at the scenario's control interval (it sleeps to
//! each interval's deadline; when a step takes longer the lag is reported on the page, and after
//! five intervals behind it stops catching up). It keeps running while nobody is connected:
//! the machine is neutral then, held by its controller. Before each interval it checks the
//! driving page's link ([`crate::link::LinkWatch`]): a held command with no message for longer
//! than the link timeout goes neutral, the page is told (`link_lost`) and the log says so.
//!
//! One page drives at a time. A new page with the token takes over: the old one is told
//! (`taken_over`) and closed, the command goes neutral, and the new page drives once it has
//! sent a neutral command (a latched emergency stop stays latched). When the driving page goes
//! (closed, dropped), the command goes neutral. A page that sends more than its message budget
//! ([`crate::link::MessageBudget`]) or a frame over [`MAX_MESSAGE_BYTES`] is closed with a
//! reason, and the session is free at once. A bad message or a failed action answers that page
//! with an `error` message and a line in the log; nothing a page sends stops the server.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade, rejection};
use axum::extract::{RawQuery, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use tokio::net::TcpListener;
use tokio::sync::{broadcast, watch};

use crate::access::{Access, Refusal, Token};
use crate::link::{LinkState, LinkWatch, MessageBudget, StationSettings, Verdict};
use crate::protocol::{ClientMessage, MAX_MESSAGE_BYTES, ServerMessage};
use crate::session::Session;

/// The page, its script, its style and its icon, embedded at compile time (no build step).
const INDEX_HTML: &str = include_str!("../static/index.html");
const OPERATOR_JS: &str = include_str!("../static/operator.js");
const OPERATOR_CSS: &str = include_str!("../static/operator.css");
const FAVICON_SVG: &str = include_str!("../static/favicon.svg");

/// WebSocket close code of a page that broke the protocol's limits (RFC 6455: policy).
pub const CLOSE_POLICY: u16 = 1008;
/// WebSocket close code of a message too big (RFC 6455).
pub const CLOSE_TOO_BIG: u16 = 1009;
/// WebSocket close code of a page another page took over from (application range).
pub const CLOSE_TAKEN_OVER: u16 = 4001;
/// The largest frame the socket reads into memory \[bytes\]; a longer one is refused by the
/// WebSocket library before it is read. Between [`MAX_MESSAGE_BYTES`] and this the station
/// reads the frame and closes with its size named.
pub const MAX_FRAME_BYTES: usize = 1 << 20;

/// How a page's connection ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ending {
    /// The socket is gone (closed by the page, dropped, failed).
    Gone,
    /// The station sent a close frame: let the page answer it before the socket is dropped.
    Closed,
    /// The station sent a close frame in the middle of a frame it did not read: hold the
    /// socket a while unread (a socket dropped with unread data is reset at once, and the page
    /// would lose the close frame with its reason).
    ClosedUnread,
}

/// What the server shares between the simulation thread and the connections.
#[derive(Debug)]
pub struct Station {
    session: Mutex<Session>,
    record_dir: PathBuf,
    settings: StationSettings,
    token: Token,
    link: Mutex<LinkWatch>,
    /// The connection that drives (`None`: nobody).
    driver: watch::Sender<Option<u64>>,
    next_connection: AtomicU64,
    frames: broadcast::Sender<String>,
    shutdown: AtomicBool,
}

impl Station {
    /// A station around `session` with `settings` and the session `token`, saving recordings
    /// into `record_dir`.
    pub fn new(
        session: Session,
        record_dir: PathBuf,
        settings: StationSettings,
        token: Token,
    ) -> Arc<Self> {
        let (frames, _) = broadcast::channel(64);
        let (driver, _) = watch::channel(None);
        Arc::new(Self {
            session: Mutex::new(session),
            record_dir,
            link: Mutex::new(LinkWatch::new(settings.link_timeout)),
            settings,
            token,
            driver,
            next_connection: AtomicU64::new(1),
            frames,
            shutdown: AtomicBool::new(false),
        })
    }

    /// The session (a poisoned lock is taken over: the session's state is plain data). Lock
    /// order: the session before the link.
    pub fn session(&self) -> MutexGuard<'_, Session> {
        self.session
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn link(&self) -> MutexGuard<'_, LinkWatch> {
        self.link
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The settings.
    pub fn settings(&self) -> &StationSettings {
        &self.settings
    }

    /// The session token.
    pub fn token(&self) -> &Token {
        &self.token
    }

    /// Whether a page is driving now.
    pub fn is_driven(&self) -> bool {
        self.driver.borrow().is_some()
    }

    /// Whether the link to the driving page was lost (neutral until it sends a release).
    pub fn link_lost(&self) -> bool {
        self.link().lost()
    }

    /// Asks the simulation thread to end.
    pub fn shut_down(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
    }

    fn broadcast(&self, message: &ServerMessage) {
        // No receiver (nobody connected) is not an error.
        let _ = self.frames.send(message.to_json());
    }

    /// Checks the driving page's link at `now`; goes neutral when it was just lost and returns
    /// the message for the page.
    fn check_link(&self, session: &mut Session, now: Instant) -> Option<ServerMessage> {
        let mut link = self.link();
        if link.check(now) != LinkState::JustLost {
            return None;
        }
        session.release();
        let ms = link.timeout().as_secs_f64() * 1e3;
        let message = format!(
            "link lost: neutral (no message from the page for more than {ms:.0} ms while a command was held); let go of every input to drive again"
        );
        eprintln!("operator station: {message}");
        Some(ServerMessage::LinkLost { message })
    }
}

/// Starts the simulation thread of `station`: one [`Session::step`] per control interval,
/// paced by the wall clock, each frame sent to the connected page, the link checked before
/// each interval.
pub fn spawn_simulation(station: Arc<Station>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let h = station.session().control_interval();
        let interval = Duration::from_secs_f64(h);
        let mut deadline = Instant::now();
        let mut reported_stop = false;
        while !station.shutdown.load(Ordering::SeqCst) {
            deadline += interval;
            let (lost, message) = {
                let mut session = station.session();
                let lost = station.check_link(&mut session, Instant::now());
                let message = match session.step() {
                    Ok(Some(mut frame)) => {
                        reported_stop = false;
                        frame.lag_s = Instant::now()
                            .saturating_duration_since(deadline)
                            .as_secs_f64();
                        frame.link_lost = station.link_lost();
                        Some(ServerMessage::State(Box::new(frame)))
                    }
                    Ok(None) if !reported_stop => {
                        reported_stop = true;
                        let reason = session.stopped().unwrap_or("stopped").to_owned();
                        eprintln!("operator station: the run stopped: {reason}");
                        Some(ServerMessage::Stopped { reason })
                    }
                    Ok(None) => None,
                    Err(e) => {
                        eprintln!("operator station: simulation error: {e}");
                        Some(ServerMessage::Error {
                            message: format!("simulation error: {e}"),
                        })
                    }
                };
                (lost, message)
            };
            for message in [lost, message].into_iter().flatten() {
                station.broadcast(&message);
            }
            let now = Instant::now();
            if deadline > now {
                std::thread::sleep(deadline - now);
            } else if now - deadline > 5 * interval {
                // Too far behind: run as fast as possible from here, do not catch up.
                deadline = now;
            }
        }
    })
}

/// The app's state: the station and its access rules.
#[derive(Debug, Clone)]
struct App {
    station: Arc<Station>,
    access: Arc<Access>,
}

/// The app for a station bound to `bound`: the page at `/` (token required), its script, style
/// and icon, `/favicon.ico` (204), the WebSocket at `/ws` (token and Origin required); every
/// route checks `Host`.
pub fn app(station: Arc<Station>, bound: SocketAddr) -> Router {
    let access = Arc::new(Access::new(station.token.clone(), bound));
    Router::new()
        .route("/", get(page))
        .route(
            "/operator.js",
            get(|State(app): State<App>, headers: HeaderMap| async move {
                asset(
                    &app,
                    &headers,
                    "text/javascript; charset=utf-8",
                    OPERATOR_JS,
                )
            }),
        )
        .route(
            "/operator.css",
            get(|State(app): State<App>, headers: HeaderMap| async move {
                asset(&app, &headers, "text/css; charset=utf-8", OPERATOR_CSS)
            }),
        )
        .route(
            "/favicon.svg",
            get(|State(app): State<App>, headers: HeaderMap| async move {
                asset(&app, &headers, "image/svg+xml", FAVICON_SVG)
            }),
        )
        .route(
            "/favicon.ico",
            get(|State(app): State<App>, headers: HeaderMap| async move {
                match host(&app, &headers, "/favicon.ico") {
                    Ok(_) => StatusCode::NO_CONTENT.into_response(),
                    Err(refused) => refused,
                }
            }),
        )
        .route("/ws", get(websocket))
        .with_state(App { station, access })
}

/// The one-line HTTP 403 of a refusal, logged.
fn forbidden(path: &str, refusal: &Refusal) -> Response {
    eprintln!("operator station: {path}: {refusal}");
    (
        StatusCode::FORBIDDEN,
        [(header::CONTENT_TYPE, "text/plain; charset=utf-8")],
        format!("{refusal}\n"),
    )
        .into_response()
}

/// The request's `Host`, checked.
fn host<'a>(app: &App, headers: &'a HeaderMap, path: &str) -> Result<&'a str, Response> {
    let given = headers.get(header::HOST).and_then(|h| h.to_str().ok());
    app.access
        .check_host(given)
        .map_err(|r| forbidden(path, &r))
}

fn asset(
    app: &App,
    headers: &HeaderMap,
    content_type: &'static str,
    body: &'static str,
) -> Response {
    match host(app, headers, "asset") {
        Ok(_) => ([(header::CONTENT_TYPE, content_type)], body).into_response(),
        Err(refused) => refused,
    }
}

/// The page: `Host` and token checked; no caching, no referrer, no framing, scripts and
/// connections only to this station.
async fn page(State(app): State<App>, headers: HeaderMap, RawQuery(query): RawQuery) -> Response {
    let host = match host(&app, &headers, "/") {
        Ok(host) => host.to_owned(),
        Err(refused) => return refused,
    };
    if let Err(refusal) = app.access.check_token(query.as_deref()) {
        return forbidden("/", &refusal);
    }
    let policy = format!(
        "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; connect-src ws://{host}; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
    );
    let mut response = (
        [(header::CONTENT_TYPE, "text/html; charset=utf-8")],
        INDEX_HTML,
    )
        .into_response();
    let headers = response.headers_mut();
    if let Ok(policy) = HeaderValue::from_str(&policy) {
        headers.insert(header::CONTENT_SECURITY_POLICY, policy);
    }
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    headers.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    response
}

/// The WebSocket: `Host`, token and `Origin` checked before the upgrade.
async fn websocket(
    State(app): State<App>,
    headers: HeaderMap,
    RawQuery(query): RawQuery,
    ws: Result<WebSocketUpgrade, rejection::WebSocketUpgradeRejection>,
) -> Response {
    let host = match host(&app, &headers, "/ws") {
        Ok(host) => host.to_owned(),
        Err(refused) => return refused,
    };
    if let Err(refusal) = app.access.check_token(query.as_deref()) {
        return forbidden("/ws", &refusal);
    }
    let origin = headers.get(header::ORIGIN).and_then(|o| o.to_str().ok());
    if let Err(refusal) = app.access.check_origin(origin, &host) {
        return forbidden("/ws", &refusal);
    }
    let ws = match ws {
        Ok(ws) => ws,
        Err(rejection) => return rejection.into_response(),
    };
    let station = app.station.clone();
    ws.max_message_size(MAX_FRAME_BYTES)
        .max_frame_size(MAX_FRAME_BYTES)
        .on_upgrade(move |socket| connection(socket, station))
        .into_response()
}

/// Sends one message; false when the page is gone.
async fn send(socket: &mut WebSocket, message: &ServerMessage) -> bool {
    socket
        .send(Message::Text(message.to_json().into()))
        .await
        .is_ok()
}

/// Closes with `code` and `reason` (clipped to the 123 bytes a close frame holds), logged.
async fn close(socket: &mut WebSocket, code: u16, reason: &str) {
    eprintln!("operator station: closed a page ({code}): {reason}");
    let mut clipped = String::new();
    for c in reason.chars() {
        if clipped.len() + c.len_utf8() > 123 {
            break;
        }
        clipped.push(c);
    }
    let _ = socket
        .send(Message::Close(Some(CloseFrame {
            code,
            reason: clipped.into(),
        })))
        .await;
}

async fn connection(mut socket: WebSocket, station: Arc<Station>) {
    let id = station.next_connection.fetch_add(1, Ordering::SeqCst);
    let previous = {
        let mut session = station.session();
        session.release();
        station.link().new_driver();
        station.driver.send_replace(Some(id))
    };
    if previous.is_some() {
        eprintln!(
            "operator station: a page with the token took over from the page that drove; neutral until it sends a release"
        );
    } else {
        eprintln!("operator station: a page connected");
    }
    let mut driver = station.driver.subscribe();
    let ending = drive(&mut socket, &station, id, &mut driver).await;
    // The page is gone (or was closed, or taken over): if it still drove, neutral, the
    // controller holds the arm, and the session is free at once.
    {
        let mut session = station.session();
        let was_driver = station.driver.send_if_modified(|d| {
            if *d == Some(id) {
                *d = None;
                true
            } else {
                false
            }
        });
        if was_driver {
            session.release();
            station.link().release();
            eprintln!("operator station: the page disconnected; neutral, the arm is held");
        }
    }
    match ending {
        Ending::Gone => {}
        Ending::Closed => {
            // Read (and drop) what the page still sends until it answers the close, for at
            // most 2 s: a socket dropped with unread data is reset, and the page would lose
            // the reason.
            let linger = async {
                while let Some(Ok(message)) = socket.recv().await {
                    if matches!(message, Message::Close(_)) {
                        break;
                    }
                }
            };
            let _ = tokio::time::timeout(Duration::from_secs(2), linger).await;
        }
        Ending::ClosedUnread => tokio::time::sleep(Duration::from_secs(2)).await,
    }
}

async fn drive(
    socket: &mut WebSocket,
    station: &Station,
    id: u64,
    driver: &mut watch::Receiver<Option<u64>>,
) -> Ending {
    let mut frames = station.frames.subscribe();
    let hello = station.session().hello();
    let first = match hello {
        Ok(mut hello) => {
            hello.link_timeout_s = station.settings.link_timeout.as_secs_f64();
            ServerMessage::Hello(Box::new(hello))
        }
        Err(e) => ServerMessage::Error {
            message: format!("the server could not describe the machine: {e}"),
        },
    };
    if !send(socket, &first).await {
        return Ending::Gone;
    }
    let mut budget = MessageBudget::new(&station.settings, Instant::now());
    loop {
        tokio::select! {
            changed = driver.changed() => {
                let still = changed.is_ok() && *driver.borrow_and_update() == Some(id);
                if !still {
                    let message = "another page with this station's token took over: this page no longer drives (the arm was set neutral); reload to take it back".to_owned();
                    let _ = send(socket, &ServerMessage::TakenOver { message }).await;
                    close(socket, CLOSE_TAKEN_OVER, "taken over by another page").await;
                    return Ending::Closed;
                }
            }
            frame = frames.recv() => match frame {
                Ok(text) => {
                    if socket.send(Message::Text(text.into())).await.is_err() {
                        return Ending::Gone;
                    }
                }
                // A slow page skips frames.
                Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => return Ending::Gone,
            },
            incoming = socket.recv() => {
                let text = match incoming {
                    None | Some(Ok(Message::Close(_))) => return Ending::Gone,
                    Some(Err(e)) => {
                        // A frame over what the socket reads into memory: say why, go. (Any
                        // other error is a socket that is gone.)
                        let e = e.to_string();
                        if !e.contains("Space limit exceeded") {
                            return Ending::Gone;
                        }
                        station.session().release();
                        close(socket, CLOSE_TOO_BIG, &format!("closed: a frame over {MAX_FRAME_BYTES} bytes ({e})")).await;
                        return Ending::ClosedUnread;
                    }
                    Some(Ok(message)) => {
                        if !budget.take(Instant::now()) {
                            // Neutral before anything else: the session is free at once.
                            station.session().release();
                            let s = &station.settings;
                            close(socket, CLOSE_POLICY, &format!("closed: more than {} messages at once ({} a second on average); the page sends 25 a second", s.burst, s.rate_per_s)).await;
                            return Ending::Closed;
                        }
                        let size = match &message {
                            Message::Text(text) => text.len(),
                            Message::Binary(bytes) => bytes.len(),
                            _ => 0,
                        };
                        if size > MAX_MESSAGE_BYTES {
                            station.session().release();
                            close(socket, CLOSE_TOO_BIG, &format!("closed: a message of {size} bytes, over the {MAX_MESSAGE_BYTES} bytes a message may have")).await;
                            return Ending::Closed;
                        }
                        match message {
                            Message::Text(text) => text,
                            Message::Binary(_) => {
                                let message = "bad message: binary frames are not part of the protocol; send JSON text".to_owned();
                                eprintln!("operator station: {message}");
                                if !send(socket, &ServerMessage::Error { message }).await {
                                    return Ending::Gone;
                                }
                                continue;
                            }
                            _ => continue,
                        }
                    }
                };
                if let Some(answer) = handle_as(station, Some(id), text.as_str())
                    && !send(socket, &answer).await
                {
                    return Ending::Gone;
                }
            }
        }
    }
}

/// Applies one text frame from the driving page; the answer to send back, if any.
pub fn handle(station: &Station, text: &str) -> Option<ServerMessage> {
    handle_as(station, None, text)
}

/// [`handle`] for connection `id` (`None`: whoever drives): a message from a page that no
/// longer drives is dropped.
fn handle_as(station: &Station, id: Option<u64>, text: &str) -> Option<ServerMessage> {
    let parsed = ClientMessage::parse(text);
    let mut session = station.session();
    if id.is_some() && *station.driver.borrow() != id {
        return None;
    }
    let message = match parsed {
        Ok(message) => message,
        Err(e) => {
            eprintln!("operator station: {e}");
            // A bad stick message must not leave the old command running.
            session.release();
            station.link().drop_hold();
            return Some(ServerMessage::Error {
                message: e.to_string(),
            });
        }
    };
    let answer = match &message {
        ClientMessage::Input { x, z, pitch } => {
            let neutral = *x == 0.0 && *z == 0.0 && *pitch == 0.0;
            match station.link().input(Instant::now(), neutral) {
                Verdict::Drive => match session.input(*x, *z, *pitch) {
                    Ok(()) => return None,
                    Err(message) => Err(message),
                },
                Verdict::Neutral { tell } => {
                    session.release();
                    if !tell {
                        return None;
                    }
                    Err("not driving: after a lost link or a new page the command stays neutral until every input is released (send `release`)".to_owned())
                }
            }
        }
        ClientMessage::Release => {
            station.link().release();
            session
                .apply(&message, &station.record_dir)
                .map_err(|e| e.to_string())
        }
        ClientMessage::Stop => {
            eprintln!("operator station: EMERGENCY STOP pressed on the page");
            station.link().release();
            session
                .apply(&message, &station.record_dir)
                .map_err(|e| e.to_string())
        }
        ClientMessage::Restart => match session.restarted() {
            Ok(fresh) => {
                *session = fresh;
                Ok(ServerMessage::Notice {
                    message: "restarted: the machine is back at its start, the recording cleared"
                        .into(),
                })
            }
            Err(e) => Err(format!("restart failed: {e}")),
        },
        other => session
            .apply(other, &station.record_dir)
            .map_err(|e| e.to_string()),
    };
    match answer {
        Ok(answer) => Some(answer),
        Err(message) => {
            eprintln!("operator station: {message}");
            Some(ServerMessage::Error { message })
        }
    }
}

/// Binds `ip`:`port` (0: any free port).
///
/// # Errors
/// The port cannot be bound.
pub async fn bind(ip: IpAddr, port: u16) -> std::io::Result<(TcpListener, SocketAddr)> {
    let listener = TcpListener::bind((ip, port)).await?;
    let address = listener.local_addr()?;
    Ok((listener, address))
}

/// Serves `station` on `listener` until the process ends (the simulation thread started here).
///
/// # Errors
/// The server fails (not for anything a page sends).
pub async fn serve(listener: TcpListener, station: Arc<Station>) -> std::io::Result<()> {
    let bound = listener.local_addr()?;
    let simulation = spawn_simulation(station.clone());
    let result = axum::serve(listener, app(station.clone(), bound)).await;
    station.shut_down();
    let _ = simulation.join();
    result
}

/// Loads the scenario at `scenario`, checks `settings`, makes the session token, binds
/// `settings.bind`:`port` (0: any free port), calls `bound` with the address and the URL to
/// open (the token in it), and serves until the process ends; recordings go to `record_dir`.
/// Runs its own tokio runtime (the caller needs none).
///
/// # Errors
/// A scenario that does not load, settings out of range, no randomness for the token, a port
/// that cannot be bound, or a server failure.
pub fn run_blocking(
    scenario: &std::path::Path,
    port: u16,
    settings: StationSettings,
    record_dir: PathBuf,
    bound: impl FnOnce(SocketAddr, &str),
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    settings.validate()?;
    let setup = sim_harness::scenario::Setup::load(scenario)?;
    let base = scenario
        .parent()
        .unwrap_or_else(|| std::path::Path::new("."))
        .to_path_buf();
    let session = Session::new(setup, &base)?;
    let token = Token::random()?;
    let ip = settings.bind;
    let station = Station::new(session, record_dir, settings, token.clone());
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let (listener, address) = bind(ip, port).await.map_err(|e| {
            std::io::Error::new(e.kind(), format!("cannot listen on {ip}:{port}: {e}"))
        })?;
        bound(address, &Access::new(token, address).url());
        serve(listener, station).await
    })?;
    Ok(())
}
