//! The page, the WebSocket and the action endpoints (documented in `docs/dashboard.md`).

use crate::snapshot::take;
use crate::{lock, AppState};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use control::ControllerConfig;
use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;
use swarm::{letters, GainEdit, Selection};

type Shared = State<Arc<AppState>>;

const INDEX: &str = include_str!("../assets/index.html");
const SCRIPT: &str = include_str!("../assets/app.js");
const STYLE: &str = include_str!("../assets/style.css");

pub(crate) async fn index() -> Response {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], INDEX).into_response()
}

pub(crate) async fn script() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        SCRIPT,
    )
        .into_response()
}

pub(crate) async fn style() -> Response {
    ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], STYLE).into_response()
}

pub(crate) async fn state(State(s): Shared) -> Response {
    Json(take(&s)).into_response()
}

pub(crate) async fn websocket(State(s): Shared, ws: WebSocketUpgrade) -> Response {
    ws.on_upgrade(move |socket| push(socket, s))
}

/// Sends a snapshot `update_hz` times a second until the page goes away.
async fn push(mut socket: WebSocket, s: Arc<AppState>) {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / s.update_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = tick.tick() => {
                let Ok(text) = serde_json::to_string(&take(&s)) else { continue };
                if socket.send(Message::Text(text.into())).await.is_err() {
                    return;
                }
            }
            incoming = socket.recv() => match incoming {
                // The page sends nothing that matters; a close or an error ends the stream.
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => {}
            },
        }
    }
}

/// `Authorization: Bearer TOKEN` or `X-Airswarm-Token: TOKEN`, when a token is set.
fn authorised(s: &AppState, headers: &HeaderMap) -> Result<(), Response> {
    let Some(want) = &s.token else { return Ok(()) };
    let given = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .or_else(|| {
            headers
                .get("x-airswarm-token")
                .and_then(|v| v.to_str().ok())
        });
    // Compared in constant time, so the answer's timing tells nothing of the token.
    let same = given.is_some_and(|g| {
        g.len() == want.len()
            && g.bytes()
                .zip(want.bytes())
                .fold(0u8, |acc, (a, b)| acc | (a ^ b))
                == 0
    });
    if same {
        Ok(())
    } else {
        Err((
            StatusCode::UNAUTHORIZED,
            Json(json!({"error": "this dashboard needs its token: Authorization: Bearer TOKEN"})),
        )
            .into_response())
    }
}

fn bad(why: String) -> Response {
    (StatusCode::BAD_REQUEST, Json(json!({ "error": why }))).into_response()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Drones {
    drones: Selection,
}

fn select(s: &AppState, sel: &Selection) -> Result<Vec<String>, Response> {
    sel.resolve(&s.flight.ids()).map_err(|e| bad(e.to_string()))
}

fn parse<T: serde::de::DeserializeOwned>(body: &str) -> Result<T, Response> {
    serde_json::from_str(body).map_err(|e| bad(format!("request body: {e}")))
}

fn note(s: &AppState, what: String) {
    lock(&s.log).push(s.flight.clock_s(), what);
}

fn results(
    s: &AppState,
    verb: &str,
    r: Vec<(String, Result<(), flight::FlightError>)>,
) -> Response {
    let map: BTreeMap<String, String> = r
        .into_iter()
        .map(|(id, r)| {
            (
                id,
                r.map_or_else(|e| format!("error: {e}"), |_| "ok".into()),
            )
        })
        .collect();
    note(
        s,
        format!(
            "{verb} {}",
            map.iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    );
    Json(json!({ "results": map })).into_response()
}

/// The token checked, then the drones a `{"drones": ...}` body selects.
fn authorised_selection(
    s: &AppState,
    headers: &HeaderMap,
    body: &str,
) -> Result<Vec<String>, Response> {
    authorised(s, headers)?;
    parse::<Drones>(body).and_then(|d| select(s, &d.drones))
}

/// Checks the token and the body, then runs `act` on the selected drones.
async fn act<F, Fut>(
    s: Arc<AppState>,
    headers: HeaderMap,
    body: String,
    verb: &str,
    act: F,
) -> Response
where
    F: FnOnce(Arc<AppState>, Vec<String>) -> Fut,
    Fut: std::future::Future<Output = Vec<(String, Result<(), flight::FlightError>)>>,
{
    let ids = match authorised_selection(&s, &headers, &body) {
        Ok(ids) => ids,
        Err(r) => return r,
    };
    let r = act(s.clone(), ids).await;
    results(&s, verb, r)
}

pub(crate) async fn takeoff(State(s): Shared, headers: HeaderMap, body: String) -> Response {
    act(s, headers, body, "takeoff", |s, ids| async move {
        s.flight.takeoff(&ids).await
    })
    .await
}

pub(crate) async fn land(State(s): Shared, headers: HeaderMap, body: String) -> Response {
    act(s, headers, body, "land", |s, ids| async move {
        end_mission(&s);
        s.flight.land(&ids).await
    })
    .await
}

pub(crate) async fn emergency(State(s): Shared, headers: HeaderMap, body: String) -> Response {
    act(s, headers, body, "emergency", |s, ids| async move {
        end_mission(&s);
        s.flight.emergency(&ids).await
    })
    .await
}

pub(crate) async fn stop(State(s): Shared, headers: HeaderMap, body: String) -> Response {
    act(s, headers, body, "stop", |s, ids| async move {
        end_mission(&s);
        s.flight.stop(&ids)
    })
    .await
}

fn end_mission(s: &AppState) {
    if let Some(t) = lock(&s.mission).take() {
        t.abort();
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Letters {
    drones: Selection,
    letters: String,
    #[serde(default = "default_width")]
    width_m: f64,
    #[serde(default = "default_height")]
    height_m: f64,
}

fn default_width() -> f64 {
    letters::DEFAULT_SIZE_M.0
}

fn default_height() -> f64 {
    letters::DEFAULT_SIZE_M.1
}

/// Uploads one letter per drone, upright 0.3 m in front of where it holds, flies each to its
/// letter's start, then starts all together; answers at once (202) and runs in the background.
pub(crate) async fn letters(State(s): Shared, headers: HeaderMap, body: String) -> Response {
    if let Err(r) = authorised(&s, &headers) {
        return r;
    }
    let req: Letters = match parse(&body) {
        Ok(r) => r,
        Err(r) => return r,
    };
    let ids = match select(&s, &req.drones) {
        Ok(ids) => ids,
        Err(r) => return r,
    };
    let chars = match letters::parse(&req.letters) {
        Ok(c) => c,
        Err(e) => return bad(e.to_string()),
    };
    let here = |id: &str| letters::holding_point(&s.flight, id);
    let plans = match letters::plan(&ids, &chars, (req.width_m, req.height_m), s.speed_m_s, here) {
        Ok(p) => p,
        Err(e @ swarm::SwarmError::NotHolding(_)) => {
            return (
                StatusCode::CONFLICT,
                Json(json!({ "error": e.to_string() })),
            )
                .into_response()
        }
        Err(e) => return bad(e.to_string()),
    };
    end_mission(&s);
    let state = s.clone();
    let task = tokio::spawn(async move {
        let at_start = letters::upload_and_go_to_start(&state.flight, &plans).await;
        let ready: Vec<String> = at_start
            .into_iter()
            .filter(|(_, r)| r.is_ok())
            .map(|(id, _)| id)
            .collect();
        let r = state
            .flight
            .run_trajectories(&ready, Duration::from_millis(500))
            .await;
        let done: Vec<String> = plans
            .iter()
            .map(|p| {
                let ok = r.iter().any(|(id, r)| *id == p.id && r.is_ok());
                format!("{} {}", p.id, if ok { "done" } else { "failed" })
            })
            .collect();
        note(&state, format!("letters: {}", done.join(", ")));
    });
    *lock(&s.mission) = Some(task);
    note(
        &s,
        format!("letters {} started", chars.iter().collect::<String>()),
    );
    (StatusCode::ACCEPTED, Json(json!({ "started": ids }))).into_response()
}

/// Starts the trajectories uploaded to the selected drones (e.g. by `airswarm run`'s `traj`)
/// together; answers at once (202) and runs in the background.
pub(crate) async fn start(State(s): Shared, headers: HeaderMap, body: String) -> Response {
    let ids = match authorised_selection(&s, &headers, &body) {
        Ok(ids) => ids,
        Err(r) => return r,
    };
    let missing: Vec<&String> = ids
        .iter()
        .filter(|id| s.flight.uploaded_path(id).is_none())
        .collect();
    if !missing.is_empty() {
        return (
            StatusCode::CONFLICT,
            Json(json!({ "error": format!("no trajectory uploaded to {missing:?}") })),
        )
            .into_response();
    }
    end_mission(&s);
    let state = s.clone();
    let started = ids.clone();
    let task = tokio::spawn(async move {
        let r = state
            .flight
            .run_trajectories(&ids, Duration::from_millis(500))
            .await;
        let done: Vec<String> = r
            .iter()
            .map(|(id, r)| format!("{id} {}", if r.is_ok() { "done" } else { "failed" }))
            .collect();
        note(&state, format!("trajectories: {}", done.join(", ")));
    });
    *lock(&s.mission) = Some(task);
    note(
        &s,
        format!("trajectories started on {}", started.join(", ")),
    );
    (StatusCode::ACCEPTED, Json(json!({ "started": started }))).into_response()
}

fn gains_json(c: &ControllerConfig) -> Value {
    json!({
        "kp": c.gains.kp, "kd": c.gains.kd, "alpha": c.alpha, "beta": c.beta,
        "max_speed_m_s": c.max_speed_m_s, "max_vertical_m_s": c.max_vertical_m_s,
        "max_yaw_rate_deg_s": c.max_yaw_rate_deg_s, "rate_hz": c.rate_hz,
        "velocity_feedforward": c.velocity_feedforward,
    })
}

pub(crate) async fn gains(State(s): Shared) -> Response {
    Json(gains_json(&s.flight.config().controller)).into_response()
}

/// Changes only the fields given; every value must be finite, limits and rate positive.
pub(crate) async fn set_gains(State(s): Shared, headers: HeaderMap, body: String) -> Response {
    if let Err(r) = authorised(&s, &headers) {
        return r;
    }
    let e: GainEdit = match parse(&body) {
        Ok(e) => e,
        Err(r) => return r,
    };
    let c = match e.apply(&s.flight.config().controller) {
        Ok(c) => c,
        Err(e) => return bad(e.to_string()),
    };
    s.flight.set_controller(c.clone());
    note(&s, format!("gains kp {:?} kd {:?}", c.gains.kp, c.gains.kd));
    Json(gains_json(&c)).into_response()
}
