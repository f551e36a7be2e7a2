//! The web server: axum on 127.0.0.1, the page at `/` (embedded in the binary), the WebSocket
//! at `/ws`, and the simulation thread that steps the session in real time.
//!
//! The simulation runs on a thread of its own at the scenario's control interval (it sleeps to
//! each interval's deadline; when a step takes longer the lag is reported on the page, and after
//! five intervals behind it stops catching up). It keeps running while nobody is connected:
//! the machine is neutral then, held by its controller. One page drives at a time: a second
//! connection gets a `refused` message and is closed. When the driving page goes (closed,
//! dropped), the command goes neutral. A bad message or a failed action answers that page with
//! an `error` message and a line in the log; nothing a page sends stops the server.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::header;
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use tokio::net::TcpListener;
use tokio::sync::broadcast;

use crate::protocol::{ClientMessage, ServerMessage};
use crate::session::Session;

/// The page, its script and its style, embedded at compile time (no build step).
const INDEX_HTML: &str = include_str!("../static/index.html");
const OPERATOR_JS: &str = include_str!("../static/operator.js");

/// What the server shares between the simulation thread and the connections.
#[derive(Debug)]
pub struct Station {
    session: Mutex<Session>,
    record_dir: PathBuf,
    driving: AtomicBool,
    frames: broadcast::Sender<String>,
    shutdown: AtomicBool,
}

impl Station {
    /// A station around `session`, saving recordings into `record_dir`.
    pub fn new(session: Session, record_dir: PathBuf) -> Arc<Self> {
        let (frames, _) = broadcast::channel(64);
        Arc::new(Self {
            session: Mutex::new(session),
            record_dir,
            driving: AtomicBool::new(false),
            frames,
            shutdown: AtomicBool::new(false),
        })
    }

    /// The session (a poisoned lock is taken over: the session's state is plain data).
    pub fn session(&self) -> MutexGuard<'_, Session> {
        self.session
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Whether a page is driving now.
    pub fn is_driven(&self) -> bool {
        self.driving.load(Ordering::SeqCst)
    }

    /// Asks the simulation thread to end.
    pub fn shut_down(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
    }

    fn broadcast(&self, message: &ServerMessage) {
        // No receiver (nobody connected) is not an error.
        let _ = self.frames.send(message.to_json());
    }
}

/// Starts the simulation thread of `station`: one [`Session::step`] per control interval,
/// paced by the wall clock, each frame sent to the connected page.
pub fn spawn_simulation(station: Arc<Station>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let h = station.session().control_interval();
        let interval = Duration::from_secs_f64(h);
        let mut deadline = Instant::now();
        let mut reported_stop = false;
        while !station.shutdown.load(Ordering::SeqCst) {
            deadline += interval;
            let message = {
                let mut session = station.session();
                match session.step() {
                    Ok(Some(mut frame)) => {
                        reported_stop = false;
                        frame.lag_s = Instant::now()
                            .saturating_duration_since(deadline)
                            .as_secs_f64();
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
                }
            };
            if let Some(message) = message {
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

/// The app: the page at `/`, its script at `/operator.js`, the WebSocket at `/ws`.
pub fn app(station: Arc<Station>) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX_HTML) }))
        .route(
            "/operator.js",
            get(|| async {
                (
                    [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
                    OPERATOR_JS,
                )
            }),
        )
        .route("/ws", get(websocket))
        .with_state(station)
}

/// Binds 127.0.0.1:`port` (0: any free port).
///
/// # Errors
/// The port cannot be bound.
pub async fn bind(port: u16) -> std::io::Result<(TcpListener, SocketAddr)> {
    let listener = TcpListener::bind(("127.0.0.1", port)).await?;
    let address = listener.local_addr()?;
    Ok((listener, address))
}

/// Serves `station` on `listener` until the process ends (the simulation thread started here).
///
/// # Errors
/// The server fails (not for anything a page sends).
pub async fn serve(listener: TcpListener, station: Arc<Station>) -> std::io::Result<()> {
    let simulation = spawn_simulation(station.clone());
    let result = axum::serve(listener, app(station.clone())).await;
    station.shut_down();
    let _ = simulation.join();
    result
}

async fn websocket(ws: WebSocketUpgrade, State(station): State<Arc<Station>>) -> Response {
    ws.max_message_size(crate::protocol::MAX_MESSAGE_BYTES * 4)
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

async fn connection(mut socket: WebSocket, station: Arc<Station>) {
    if station
        .driving
        .compare_exchange(false, true, Ordering::SeqCst, Ordering::SeqCst)
        .is_err()
    {
        eprintln!("operator station: refused a second page (one session at a time)");
        let _ = send(
            &mut socket,
            &ServerMessage::Refused {
                message: "another page is driving this machine: one session at a time; close it, then reload".into(),
            },
        )
        .await;
        let _ = socket.send(Message::Close(None)).await;
        return;
    }
    eprintln!("operator station: a page connected");
    drive(&mut socket, &station).await;
    // The page is gone: neutral, the controller holds the arm.
    station.session().release();
    station.driving.store(false, Ordering::SeqCst);
    eprintln!("operator station: the page disconnected; neutral, the arm is held");
}

async fn drive(socket: &mut WebSocket, station: &Station) {
    let mut frames = station.frames.subscribe();
    let hello = station.session().hello();
    let first = match hello {
        Ok(hello) => ServerMessage::Hello(Box::new(hello)),
        Err(e) => ServerMessage::Error {
            message: format!("the server could not describe the machine: {e}"),
        },
    };
    if !send(socket, &first).await {
        return;
    }
    loop {
        tokio::select! {
            frame = frames.recv() => match frame {
                Ok(text) => {
                    if socket.send(Message::Text(text.into())).await.is_err() {
                        return;
                    }
                }
                // A slow page skips frames.
                Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => return,
            },
            incoming = socket.recv() => {
                let text = match incoming {
                    Some(Ok(Message::Text(text))) => text,
                    Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                    Some(Ok(Message::Binary(_))) => {
                        let message = "bad message: binary frames are not part of the protocol; send JSON text".to_owned();
                        eprintln!("operator station: {message}");
                        if !send(socket, &ServerMessage::Error { message }).await {
                            return;
                        }
                        continue;
                    }
                    Some(Ok(_)) => continue,
                };
                if let Some(answer) = handle(station, text.as_str())
                    && !send(socket, &answer).await
                {
                    return;
                }
            }
        }
    }
}

/// Applies one text frame from the driving page; the answer to send back, if any.
pub fn handle(station: &Station, text: &str) -> Option<ServerMessage> {
    let message = match ClientMessage::parse(text) {
        Ok(message) => message,
        Err(e) => {
            eprintln!("operator station: {e}");
            // A bad stick message must not leave the old command running.
            station.session().release();
            return Some(ServerMessage::Error {
                message: e.to_string(),
            });
        }
    };
    let mut session = station.session();
    let answer = match &message {
        ClientMessage::Input { x, z, pitch } => match session.input(*x, *z, *pitch) {
            Ok(()) => return None,
            Err(message) => Err(message),
        },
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

/// Loads the scenario at `scenario`, binds 127.0.0.1:`port` (0: any free port), calls
/// `bound` with the address, and serves until the process ends; recordings go to
/// `record_dir`. Runs its own tokio runtime (the caller needs none).
///
/// # Errors
/// A scenario that does not load, a port that cannot be bound, or a server failure.
pub fn run_blocking(
    scenario: &std::path::Path,
    port: u16,
    record_dir: PathBuf,
    bound: impl FnOnce(SocketAddr),
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let setup = sim_harness::scenario::Setup::load(scenario)?;
    let base = scenario
        .parent()
        .unwrap_or_else(|| std::path::Path::new("."))
        .to_path_buf();
    let session = Session::new(setup, &base)?;
    let station = Station::new(session, record_dir);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let (listener, address) = bind(port).await.map_err(|e| {
            std::io::Error::new(e.kind(), format!("cannot listen on 127.0.0.1:{port}: {e}"))
        })?;
        bound(address);
        serve(listener, station).await
    })?;
    Ok(())
}
