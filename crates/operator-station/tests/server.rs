//! The server over a real socket, as a page talks to it: the greeting and frames, a bad
//! message answered with a clear line (the server goes on), one session at a time, and neutral
//! when the driving page goes.

use std::path::Path;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use operator_station::{Session, Station, bind, serve};
use sim_harness::scenario::Setup;
use tokio_tungstenite::tungstenite::Message;

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_page_drives_bad_messages_are_answered_and_leaving_means_neutral() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square/nominal.ron");
    let setup = Setup::load(&path).expect("scenario");
    let session = Session::new(setup, path.parent().expect("folder")).expect("session");
    let station = Station::new(
        session,
        std::env::temp_dir().join("operator-station-server"),
    );
    let (listener, address) = bind(0).await.expect("bind");
    assert!(address.ip().is_loopback());
    let server = tokio::spawn(serve(listener, station.clone()));

    // The page.
    let page = get_page(address).await;
    assert!(page.contains("operator.js"), "{page}");

    let url = format!("ws://{address}/ws");
    let (mut first, _) = tokio_tungstenite::connect_async(&url)
        .await
        .expect("connect");
    let hello = next_of(&mut first, "hello").await;
    assert_eq!(hello["scenario"], "nominal");
    assert_eq!(hello["l_min"].as_array().map(Vec::len), Some(4));
    next_of(&mut first, "state").await;

    // A second page is refused with a clear line and closed.
    let (mut second, _) = tokio_tungstenite::connect_async(&url)
        .await
        .expect("connect");
    let refused = next_of(&mut second, "refused").await;
    assert!(
        refused["message"]
            .as_str()
            .is_some_and(|m| m.contains("one session at a time")),
        "{refused}"
    );

    // A bad message: a clear line back, and the simulation goes on.
    first
        .send(Message::Text(
            r#"{"type":"input","x":0.2,"z":null,"pitch":0}"#.into(),
        ))
        .await
        .expect("send");
    let error = next_of(&mut first, "error").await;
    assert!(
        error["message"]
            .as_str()
            .is_some_and(|m| m.contains("field `z` = null")),
        "{error}"
    );
    first.send(Message::Text("{{{".into())).await.expect("send");
    let error = next_of(&mut first, "error").await;
    assert!(
        error["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("bad message: not a JSON message")),
        "{error}"
    );

    // Driving: the frames carry the command held.
    first
        .send(Message::Text(
            r#"{"type":"input","x":0.5,"z":0,"pitch":0}"#.into(),
        ))
        .await
        .expect("send");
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
    let (mut third, _) = tokio_tungstenite::connect_async(&url)
        .await
        .expect("connect");
    next_of(&mut third, "hello").await;
    let frame = next_of(&mut third, "state").await;
    assert_eq!(frame["command"], serde_json::json!([0.0, 0.0, 0.0]));

    station.shut_down();
    server.abort();
}

/// GET / over a plain socket (HTTP/1.0, no client library needed).
async fn get_page(address: std::net::SocketAddr) -> String {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut stream = tokio::net::TcpStream::connect(address)
        .await
        .expect("connect");
    stream
        .write_all(b"GET / HTTP/1.0\r\nHost: localhost\r\n\r\n")
        .await
        .expect("request");
    let mut text = String::new();
    stream.read_to_string(&mut text).await.expect("response");
    assert!(
        text.starts_with("HTTP/1.0 200") || text.starts_with("HTTP/1.1 200"),
        "{text}"
    );
    text
}

#[test]
fn the_pages_save_and_restart_go_through_the_station() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square/nominal.ron");
    let setup = Setup::load(&path).expect("scenario");
    let session = Session::new(setup, path.parent().expect("folder")).expect("session");
    let dir = std::env::temp_dir().join(format!("operator-station-save-{}", std::process::id()));
    let station = Station::new(session, dir.clone());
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
    let _ = std::fs::remove_dir_all(&dir);
}
