//! The control service: request–response between `hil` clients and the daemon (load, start,
//! stop, status, shutdown), at most [`MAX_CONTROL_CLIENTS`] at once. Never on the cycle's path.
use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use shm_schema::{ControlAnswer, ControlRequest, FrameError};

use crate::endpoint::port_error;
use crate::{Endpoint, ExchangeError};

fn factory(
    ep: &Endpoint,
) -> Result<
    iceoryx2::service::port_factory::request_response::PortFactory<
        ipc::Service,
        ControlRequest,
        (),
        ControlAnswer,
        (),
    >,
    ExchangeError,
> {
    let name = ep.names().control();
    let service: ServiceName = name
        .as_str()
        .try_into()
        .map_err(|e| ExchangeError::Service {
            service: name.clone(),
            detail: format!("{e:?}"),
        })?;
    ep.node()
        .service_builder(&service)
        .request_response::<ControlRequest, ControlAnswer>()
        .max_servers(1)
        // Room for a lab's worth of clients at once (every `hil run`, `status` and `stop`
        // holds one while it runs); a submission refused for want of a port would not
        // name its experiment.
        .max_clients(MAX_CONTROL_CLIENTS)
        .max_nodes(MAX_CONTROL_CLIENTS + 4)
        .open_or_create()
        .map_err(|e| {
            use crate::endpoint::Refusal;
            use iceoryx2::service::builder::request_response::{
                RequestResponseCreateError as C, RequestResponseOpenError as O,
                RequestResponseOpenOrCreateError as E,
            };
            let kind = match e {
                E::RequestResponseOpenError(
                    O::IncompatibleRequestType
                    | O::IncompatibleResponseType
                    | O::IncompatibleAttributes
                    | O::IncompatibleMessagingPattern
                    | O::IncompatibleOverflowBehaviorForRequests
                    | O::IncompatibleOverflowBehaviorForResponses
                    | O::IncompatibleBehaviorForFireAndForgetRequests,
                ) => Refusal::Incompatible,
                E::RequestResponseOpenError(
                    O::InsufficientPermissions | O::InternalFailure | O::ServiceInCorruptedState,
                )
                | E::RequestResponseCreateError(
                    C::InsufficientPermissions | C::InternalFailure | C::ServiceInCorruptedState,
                ) => Refusal::Access,
                _ => Refusal::Other,
            };
            crate::endpoint::refusal(ep.names(), &name, kind, format!("{e:?}"))
        })
}

/// The rigs on this machine with a control service: a daemon serving it, or clients
/// waiting for one. Sorted; empty when nothing can be listed.
pub fn rigs() -> Vec<String> {
    // As every endpoint does: iceoryx2's notes about its defaults are not for users.
    set_log_level_from_env_or(LogLevel::Error);
    let mut out = Vec::new();
    let _ = ipc::Service::list(Config::global_config(), |s| {
        let name = s.static_details.name().as_str();
        if let Some(rig) = name
            .strip_prefix("piezo-hil/")
            .and_then(|r| r.strip_suffix("/control"))
        {
            out.push(rig.to_owned());
        }
        CallbackProgression::Continue
    });
    out.sort();
    out.dedup();
    out
}

/// Clients the control service admits at once.
pub const MAX_CONTROL_CLIENTS: usize = 32;

/// The daemon's end of the control service. Runs in a non-real-time thread.
pub struct ControlServer {
    server: Server<ipc::Service, ControlRequest, (), ControlAnswer, ()>,
}

impl ControlServer {
    /// Opens the control service as its only server.
    pub fn open(ep: &Endpoint) -> Result<Self, ExchangeError> {
        let server = factory(ep)?.server_builder().create().map_err(|e| {
            port_error(
                "control server (is another hil-daemon running for this rig?)",
                ep.names().control(),
                e,
            )
        })?;
        Ok(Self { server })
    }

    /// Answers every waiting request with `handle`; returns how many were handled.
    pub fn serve(
        &self,
        mut handle: impl FnMut(&ControlRequest, &mut ControlAnswer),
    ) -> Result<usize, ExchangeError> {
        let mut n = 0;
        loop {
            let active = match self.server.receive() {
                Ok(Some(a)) => a,
                Ok(None) => return Ok(n),
                Err(_) => {
                    return Err(ExchangeError::Receive {
                        service: "control",
                        detail: "receive failed",
                    })
                }
            };
            let request = active.payload();
            let mut answer = Box::new(ControlAnswer::empty(request.header.seq));
            handle(request, &mut answer);
            let response = active.loan_uninit().map_err(|_| ExchangeError::Send {
                service: "control",
                detail: "loan failed",
            })?;
            response
                .write_payload(*answer)
                .send()
                .map_err(|_| ExchangeError::Send {
                    service: "control",
                    detail: "send failed",
                })?;
            n += 1;
        }
    }
}

/// A client of the daemon's control service (the `hil` CLI, tests).
pub struct ControlClient {
    client: Client<ipc::Service, ControlRequest, (), ControlAnswer, ()>,
    seq: u64,
}

/// Why a control request got no usable answer.
#[derive(Debug, thiserror::Error)]
pub enum ControlCallError {
    /// Transport failure.
    #[error(transparent)]
    Exchange(#[from] ExchangeError),
    /// No daemon answered in time.
    #[error(
        "no answer from hil-daemon on {service:?} within {timeout:?}: is it running for this rig?"
    )]
    Timeout {
        /// Service name.
        service: String,
        /// How long we waited.
        timeout: Duration,
    },
    /// The answer was malformed.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// The text does not fit.
    #[error(transparent)]
    TooLong(#[from] shm_schema::TextTooLong),
}

impl ControlClient {
    /// Opens the control service as a client.
    pub fn open(ep: &Endpoint) -> Result<Self, ExchangeError> {
        let client = factory(ep)?
            .client_builder()
            .create()
            .map_err(|e| port_error("control client", ep.names().control(), e))?;
        Ok(Self { client, seq: 0 })
    }

    /// Sends `command` with `text` and waits up to `timeout` for the answer.
    pub fn call(
        &mut self,
        ep: &Endpoint,
        command: u32,
        text: &str,
        timeout: Duration,
    ) -> Result<Box<ControlAnswer>, ControlCallError> {
        self.call_run(ep, command, 0, text, timeout)
    }

    /// As [`ControlClient::call`], about the run `run_id` (0: whichever).
    pub fn call_run(
        &mut self,
        ep: &Endpoint,
        command: u32,
        run_id: u64,
        text: &str,
        timeout: Duration,
    ) -> Result<Box<ControlAnswer>, ControlCallError> {
        self.seq += 1;
        let mut request = Box::new(ControlRequest::new(self.seq, command, run_id));
        request.set_text(text)?;
        let loan = self.client.loan_uninit().map_err(|_| ExchangeError::Send {
            service: "control",
            detail: "loan failed",
        })?;
        let pending = loan
            .write_payload(*request)
            .send()
            .map_err(|_| ExchangeError::Send {
                service: "control",
                detail: "send failed",
            })?;
        let start = Instant::now();
        loop {
            match pending.receive() {
                Ok(Some(answer)) => {
                    let answer = Box::new(*answer.payload());
                    answer.validated_text()?;
                    return Ok(answer);
                }
                Ok(None) => {}
                Err(_) => {
                    return Err(ExchangeError::Receive {
                        service: "control",
                        detail: "receive failed",
                    }
                    .into())
                }
            }
            if start.elapsed() > timeout {
                return Err(ControlCallError::Timeout {
                    service: ep.names().control(),
                    timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}
