//! Services: `takeoff`, `land`, `emergency` (std_srvs/Trigger) and `tello_action`
//! (tello_msgs/TelloAction, as clydemcqueen/tello_ros) per drone, and `/all/takeoff`,
//! `/all/land`, `/all/emergency` for the whole swarm. Each request is answered when the flight
//! has done it (or failed), so a caller that awaits the reply knows the outcome.

use crate::msg::{self, Time};
use crate::topics::Outlet;
use crate::{
    count, count_refused, create, reliable, RosCounts, RosDrone, RosError, ServiceMapping,
};
use flight::{Flight, FlightError};
use futures::StreamExt;
use ros2_client::{AService, Message, Name, Node, Server, ServiceTypeName};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a reply waits for this side to discover the client's response reader (see
/// [`reply`]); a client that never shows its reader still gets the reply then, to no one.
const CLIENT_READER_WAIT: Duration = Duration::from_secs(5);

type Trigger = AService<msg::TriggerRequest, msg::TriggerResponse>;
type TelloAction = AService<msg::TelloActionRequest, msg::TelloActionResponse>;

impl ros2_client::Message for msg::TriggerRequest {}
impl ros2_client::Message for msg::TriggerResponse {}
impl ros2_client::Message for msg::TelloActionRequest {}
impl ros2_client::Message for msg::TelloActionResponse {}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Action {
    Takeoff,
    Land,
    Emergency,
}

struct TriggerServer {
    name: String,
    action: Action,
    /// The drones it acts on: one, or all for `/all/...`.
    ids: Vec<String>,
    server: Server<Trigger>,
}

struct ActionServer {
    name: String,
    id: String,
    server: Server<TelloAction>,
}

#[derive(Default)]
pub(crate) struct Servers {
    triggers: Vec<TriggerServer>,
    actions: Vec<ActionServer>,
}

fn mapping(m: ServiceMapping) -> ros2_client::ServiceMapping {
    match m {
        ServiceMapping::Cyclone => ros2_client::ServiceMapping::Cyclone,
        ServiceMapping::FastDds => ros2_client::ServiceMapping::Enhanced,
    }
}

impl Servers {
    pub(crate) fn new(
        node: &mut Node,
        drones: &[RosDrone],
        services: ServiceMapping,
    ) -> Result<Servers, RosError> {
        let qos = reliable(10);
        let m = mapping(services);
        let mut out = Servers::default();
        let mut trigger =
            |node: &mut Node, ns: &str, action: Action, ids: Vec<String>| -> Result<(), RosError> {
                let base = match action {
                    Action::Takeoff => "takeoff",
                    Action::Land => "land",
                    Action::Emergency => "emergency",
                };
                let server = node
                    .create_server::<Trigger>(
                        m,
                        &Name::new(ns, base).map_err(create)?,
                        &ServiceTypeName::new("std_srvs", "Trigger"),
                        qos.clone(),
                        qos.clone(),
                    )
                    .map_err(create)?;
                out.triggers.push(TriggerServer {
                    name: format!("{ns}/{base}"),
                    action,
                    ids,
                    server,
                });
                Ok(())
            };
        let all: Vec<String> = drones.iter().map(|d| d.id.clone()).collect();
        for action in [Action::Takeoff, Action::Land, Action::Emergency] {
            for d in drones {
                trigger(node, &format!("/{}", d.name), action, vec![d.id.clone()])?;
            }
            trigger(node, "/all", action, all.clone())?;
        }
        for d in drones {
            let ns = format!("/{}", d.name);
            let server = node
                .create_server::<TelloAction>(
                    m,
                    &Name::new(&ns, "tello_action").map_err(create)?,
                    &ServiceTypeName::new("tello_msgs", "TelloAction"),
                    qos.clone(),
                    qos.clone(),
                )
                .map_err(create)?;
            out.actions.push(ActionServer {
                name: format!("{ns}/tello_action"),
                id: d.id.clone(),
                server,
            });
        }
        Ok(out)
    }

    pub(crate) async fn run(
        self,
        flight: Arc<Flight>,
        runtime: tokio::runtime::Handle,
        responses: HashMap<String, Arc<Outlet<msg::TelloResponse>>>,
        counts: Arc<Mutex<RosCounts>>,
    ) {
        let mut loops: Vec<futures::future::LocalBoxFuture<'_, ()>> = Vec::new();
        for t in &self.triggers {
            let (flight, runtime, counts) = (flight.clone(), runtime.clone(), counts.clone());
            loops.push(Box::pin(async move {
                let requests = t.server.receive_request_stream();
                futures::pin_mut!(requests);
                while let Some(r) = requests.next().await {
                    let Ok((id, _)) = r else { continue };
                    count(&counts, true, &t.name);
                    let response = trigger(&flight, &runtime, t.action, t.ids.clone()).await;
                    reply(&t.server, id, response, &counts).await;
                }
            }));
        }
        for a in &self.actions {
            let (flight, runtime, counts) = (flight.clone(), runtime.clone(), counts.clone());
            let response = responses.get(&a.id).cloned();
            loops.push(Box::pin(async move {
                let requests = a.server.receive_request_stream();
                futures::pin_mut!(requests);
                while let Some(r) = requests.next().await {
                    let Ok((rid, req)) = r else { continue };
                    count(&counts, true, &a.name);
                    let (rc, answer) = tello_action(&flight, &runtime, &a.id, &req.cmd).await;
                    // The answer goes out before the reply, so whoever awaited the reply has it.
                    if let (Some(out), Some(answer)) = (&response, answer) {
                        out.emit(answer, Time::now());
                    }
                    reply(&a.server, rid, msg::TelloActionResponse { rc }, &counts).await;
                }
            }));
        }
        futures::future::join_all(loops).await;
    }
}

/// Answers a request once the client's response reader is matched, as rmw_cyclonedds does: a
/// client sends as soon as it has matched its own side, and a response written before this
/// side has discovered the client's reader reaches no one (volatile), so the call would hang (a
/// Cyclone DDS client's `tello_action` went unanswered for 30 s on a busy machine). A reply DDS
/// refused is counted with the refused publications.
async fn reply<S>(
    server: &Server<S>,
    id: ros2_client::service::RmwRequestId,
    response: S::Response,
    counts: &Mutex<RosCounts>,
) where
    S: 'static + ros2_client::Service,
    S::Response: Message,
{
    let asked = Instant::now();
    while !server.response_reader_matched(&id) && asked.elapsed() < CLIENT_READER_WAIT {
        smol::Timer::after(Duration::from_millis(10)).await;
    }
    if server.async_send_response(id, response).await.is_err() {
        count_refused(counts);
    }
}

fn summary(results: &[(String, Result<(), FlightError>)]) -> msg::TriggerResponse {
    let success = !results.is_empty() && results.iter().all(|(_, r)| r.is_ok());
    let message = results
        .iter()
        .map(|(id, r)| match r {
            Ok(()) => format!("{id}: ok"),
            Err(e) => format!("{id}: {e}"),
        })
        .collect::<Vec<_>>()
        .join("; ");
    msg::TriggerResponse { success, message }
}

async fn trigger(
    flight: &Arc<Flight>,
    runtime: &tokio::runtime::Handle,
    action: Action,
    ids: Vec<String>,
) -> msg::TriggerResponse {
    let f = flight.clone();
    let job = runtime.spawn(async move {
        match action {
            Action::Takeoff => f.takeoff(&ids).await,
            Action::Land => f.land(&ids).await,
            Action::Emergency => f.emergency(&ids).await,
        }
    });
    match job.await {
        Ok(results) => summary(&results),
        Err(e) => msg::TriggerResponse {
            success: false,
            message: format!("the flight task failed: {e}"),
        },
    }
}

/// Sends one SDK command string and waits for the drone's answer: the service's code (tello_ros's:
/// sent, not connected) and the `tello_response` (ok / error / timeout, with the text).
async fn tello_action(
    flight: &Arc<Flight>,
    runtime: &tokio::runtime::Handle,
    id: &str,
    text: &str,
) -> (u8, Option<msg::TelloResponse>) {
    let Some(drone) = flight.drone(id) else {
        return (msg::ACTION_ERROR_NOT_CONNECTED, None);
    };
    // tello_action speaks the Tello SDK's text: only a Tello takes it.
    let Some(tello) = drone.tello_sdk() else {
        return (
            msg::ACTION_OK,
            Some(msg::TelloResponse {
                rc: msg::RESPONSE_ERROR,
                str: format!("error drone {id} is a {}, not a Tello", drone.family()),
            }),
        );
    };
    if drone.connection() != drone::Connection::Connected {
        return (
            msg::ACTION_ERROR_NOT_CONNECTED,
            Some(msg::TelloResponse {
                rc: msg::RESPONSE_ERROR,
                str: "not connected".into(),
            }),
        );
    }
    let cmd = match tello::Command::parse(text.as_bytes(), tello.sdk()) {
        Ok(c) => c,
        // Not sent: the firmware would answer `error` too.
        Err(e) => {
            return (
                msg::ACTION_OK,
                Some(msg::TelloResponse {
                    rc: msg::RESPONSE_ERROR,
                    str: format!("error {e}"),
                }),
            )
        }
    };
    // A motion flown by the firmware must not fight the position controller's sticks.
    if cmd.is_motion() {
        let _ = flight.velocity(id, &control::BodyVelocity::HOVER);
    }
    let job = runtime.spawn(tello.send_sdk(cmd));
    let answer = match job.await {
        Ok(Ok(Some(reply))) => {
            let rc = if matches!(reply, tello::Reply::Error(_)) {
                msg::RESPONSE_ERROR
            } else {
                msg::RESPONSE_OK
            };
            msg::TelloResponse {
                rc,
                str: reply.to_string(),
            }
        }
        Ok(Ok(None)) => msg::TelloResponse {
            rc: msg::RESPONSE_OK,
            str: "sent (the drone answers nothing to it)".into(),
        },
        Ok(Err(drone::DroneError::Timeout { .. })) => msg::TelloResponse {
            rc: msg::RESPONSE_TIMEOUT,
            str: String::new(),
        },
        Ok(Err(drone::DroneError::Refused { reply, .. })) => msg::TelloResponse {
            rc: msg::RESPONSE_ERROR,
            str: reply,
        },
        Ok(Err(e)) => msg::TelloResponse {
            rc: msg::RESPONSE_ERROR,
            str: e.to_string(),
        },
        Err(e) => msg::TelloResponse {
            rc: msg::RESPONSE_ERROR,
            str: format!("the flight task failed: {e}"),
        },
    };
    (msg::ACTION_OK, Some(answer))
}
