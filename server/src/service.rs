//! The gRPC handlers: look the robot up, convert, call the core, convert back.

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use linkavoid::dmp::{Dmp, SphereObstacle};
use linkavoid::{StepData, StepInput};
use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::link_avoidance_server::LinkAvoidance;
use tokio::sync::Semaphore;
use tokio_stream::{Stream, StreamExt};
use tonic::codegen::http;
use tonic::{Request, Response, Status, Streaming};

use crate::codec::Inbound;
use crate::convert;
use crate::status::{map_transport_status, ServiceError};
use crate::{shortened, Limits, RobotEntry};

pub(crate) type ResponseStream =
    Pin<Box<dyn Stream<Item = Result<pb::StreamJointVelocitiesResponse, Status>> + Send>>;

/// The stream's answers as `crate::codec` encodes them.
pub(crate) type OutboundStream = Pin<Box<dyn Stream<Item = Result<Outbound, Status>> + Send>>;

/// `linkavoid.v1.LinkAvoidance`: shares the robot models, holds no session state.
#[derive(Debug, Clone)]
pub struct LinkAvoidanceService {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    robots: BTreeMap<String, Arc<RobotEntry>>,
    known: String,
    limits: Limits,
    /// Calls computing now, over all connections (at most
    /// [`Limits::max_concurrent_requests`]). A count, not a semaphore: a slot is only ever
    /// tried for, never waited for, and a semaphore's release takes its waiters' lock.
    in_flight: AtomicUsize,
    /// Threads that may run heavy work (DMPs) at once: one fewer than the cores (at least
    /// one), so that the steps always have a core.
    heavy: Arc<Semaphore>,
    /// Calls computing now, per connection (by its peer address), so that one client cannot
    /// take every slot: a connection may hold [`Limits::max_in_flight_per_connection`]. Each
    /// count is held by the calls and streams of its connection, and leaves when they all end.
    per_connection: Mutex<HashMap<SocketAddr, Weak<ConnectionShare>>>,
    /// Bytes of large answers computed and not yet taken by the transport.
    unsent: Mutex<Unsent>,
    /// Becomes true when shutdown begins: open streams end with `UNAVAILABLE`.
    stopping: tokio::sync::watch::Sender<bool>,
    /// The longest rollout whose answer (steps + 1 samples) fits both the sample and the
    /// message limits, checked before any work.
    max_rollout_steps: usize,
}

/// One connection's count of computations in flight, shared by its calls and streams: a stream
/// finds it once, when it opens, and then counts each message with an atomic add, not a
/// look-up in [`Inner::per_connection`] under its lock.
pub(crate) struct ConnectionShare {
    in_flight: AtomicUsize,
    inner: Arc<Inner>,
    address: SocketAddr,
}

impl Drop for ConnectionShare {
    fn drop(&mut self) {
        let mut shares = self
            .inner
            .per_connection
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        // Unless the connection has a new share already (made once this one could no longer be
        // upgraded), its entry goes with its last holder.
        if shares
            .get(&self.address)
            .is_some_and(|share| share.strong_count() == 0)
        {
            shares.remove(&self.address);
        }
    }
}

/// One computation's claim on the server: one of the server's count and of its connection's,
/// both given back when it is dropped. It borrows the counts (a stream's message: no reference
/// count taken and given back per message); [`OwnedSlot`] holds them for work that outlives
/// the call's borrow.
pub(crate) struct Slot<'a> {
    global: &'a AtomicUsize,
    connection: Option<&'a AtomicUsize>,
}

impl Drop for Slot<'_> {
    fn drop(&mut self) {
        release(self.global, self.connection);
    }
}

/// A [`Slot`] that keeps what it counts on alive (for a DMP's thread).
pub(crate) struct OwnedSlot {
    inner: Arc<Inner>,
    connection: Option<Arc<ConnectionShare>>,
}

impl Drop for OwnedSlot {
    fn drop(&mut self) {
        release(
            &self.inner.in_flight,
            self.connection.as_deref().map(|share| &share.in_flight),
        );
    }
}

/// Takes one of `count`, refused when `limit` are taken; exact (never refused while one is
/// free), in one atomic operation when uncontended.
fn take_one(count: &AtomicUsize, limit: usize) -> bool {
    count
        .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |taken| {
            (taken < limit).then_some(taken + 1)
        })
        .is_ok()
}

/// Gives a slot back: one of the server's count and of its connection's.
fn release(global: &AtomicUsize, connection: Option<&AtomicUsize>) {
    global.fetch_sub(1, Ordering::Relaxed);
    if let Some(count) = connection {
        count.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Bytes of answers not yet sent, in all and per connection.
#[derive(Debug, Default)]
struct Unsent {
    total: usize,
    per_connection: HashMap<SocketAddr, usize>,
}

/// A large answer's claim on the unsent-bytes budget, given back when the last clone is dropped:
/// it travels in the response's extensions to [`hold_until_sent`], which keeps it with the
/// response body. hyper takes a body's next frame only when the stream has send capacity, so
/// the body, and the claim, live until the client has read all but the last few hundred KiB.
#[derive(Clone)]
pub(crate) struct UnsentAnswer {
    _claim: Arc<UnsentClaim>,
}

struct UnsentClaim {
    inner: Arc<Inner>,
    connection: Option<SocketAddr>,
    bytes: usize,
}

impl Drop for UnsentClaim {
    fn drop(&mut self) {
        let mut unsent = self
            .inner
            .unsent
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        unsent.total -= self.bytes;
        if let Some(address) = &self.connection {
            if let Some(held) = unsent.per_connection.get_mut(address) {
                *held -= self.bytes;
                if *held == 0 {
                    unsent.per_connection.remove(address);
                }
            }
        }
    }
}

/// Moves an [`UnsentAnswer`] from the response's extensions into its body.
pub(crate) fn hold_until_sent(
    mut response: http::Response<tonic::body::Body>,
) -> http::Response<tonic::body::Body> {
    if let Some(claim) = response.extensions_mut().remove::<UnsentAnswer>() {
        response = response.map(|body| {
            tonic::body::Body::new(Holding {
                body,
                _claim: claim,
            })
        });
    }
    response
}

/// A body that keeps a claim alive as long as itself.
struct Holding {
    body: tonic::body::Body,
    _claim: UnsentAnswer,
}

impl http_body::Body for Holding {
    type Data = bytes::Bytes;
    type Error = Status;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.body.size_hint()
    }
}

/// A response stream that ends with `UNAVAILABLE` once shutdown begins (between two answers,
/// never inside one), with `DEADLINE_EXCEEDED` once its client has been silent for the idle
/// timeout, or when its inbound side ends. Its answers are computed as its inbound messages
/// come (one each, when the transport asks), so that the time of the last answer is that of
/// the last message.
struct GuardedStream {
    inner: OutboundStream,
    /// Seen at every answer: an atomic load, where polling `stopped` takes a lock.
    stopping: tokio::sync::watch::Receiver<bool>,
    /// Wakes the stream when shutdown begins while it waits for a message.
    stopped: Pin<Box<dyn std::future::Future<Output = ()> + Send>>,
    /// The waker `stopped` and `idle` hold: polling them again with the same one would only
    /// take `stopped`'s lock and register the same waker with the timer (about 0.1 µs a poll,
    /// three polls a message), since the waker they hold wakes this stream and
    /// `stopping.has_changed()` or `idle.is_elapsed()` then sees why.
    registered_waker: Option<std::task::Waker>,
    idle_timeout: Duration,
    /// When the last answer was given (or the stream opened).
    last_answer: tokio::time::Instant,
    /// Wakes the stream at the idle timeout; it is set again only when it fires early (after
    /// answers since it was set), not at every answer, which would cost a timer update each.
    idle: Pin<Box<tokio::time::Sleep>>,
    done: bool,
}

impl GuardedStream {
    fn new(
        inner: OutboundStream,
        stopping: tokio::sync::watch::Receiver<bool>,
        idle_timeout: Duration,
    ) -> Self {
        let mut stopping = stopping;
        // Opened after shutdown began: seen as a change, as a later beginning would be.
        if *stopping.borrow() {
            stopping.mark_changed();
        }
        let mut waiting = stopping.clone();
        let now = tokio::time::Instant::now();
        Self {
            inner,
            stopping,
            stopped: Box::pin(async move {
                if waiting.wait_for(|stopping| *stopping).await.is_err() {
                    std::future::pending::<()>().await;
                }
            }),
            registered_waker: None,
            idle_timeout,
            last_answer: now,
            idle: Box::pin(tokio::time::sleep_until(after(now, idle_timeout))),
            done: false,
        }
    }

    fn end(&mut self, status: Status) -> std::task::Poll<Option<Result<Outbound, Status>>> {
        self.done = true;
        std::task::Poll::Ready(Some(Err(status)))
    }
}

/// `duration` after `instant`, or as good as never for a duration too long to add.
fn after(instant: tokio::time::Instant, duration: Duration) -> tokio::time::Instant {
    instant
        .checked_add(duration)
        .unwrap_or_else(|| instant + Duration::from_secs(100 * 365 * 86_400))
}

impl Stream for GuardedStream {
    type Item = Result<Outbound, Status>;

    fn poll_next(
        mut self: Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Self::Item>> {
        use std::future::Future;
        use std::task::Poll;
        const STOPPING: &str =
            "the server is shutting down; open a new stream (to another replica)";
        if self.done {
            return Poll::Ready(None);
        }
        // The value only ever changes to true (an error: the service is gone, never while a
        // stream holds it).
        if self.stopping.has_changed().unwrap_or(false) {
            return self.end(Status::unavailable(STOPPING));
        }
        match self.inner.as_mut().poll_next(cx) {
            Poll::Ready(Some(answer)) => {
                self.last_answer = tokio::time::Instant::now();
                return Poll::Ready(Some(answer));
            }
            Poll::Ready(None) => {
                self.done = true;
                return Poll::Ready(None);
            }
            Poll::Pending => {}
        }
        let registered = self
            .registered_waker
            .as_ref()
            .is_some_and(|waker| waker.will_wake(cx.waker()));
        if !registered {
            if self.stopped.as_mut().poll(cx).is_ready() {
                return self.end(Status::unavailable(STOPPING));
            }
            self.registered_waker = Some(cx.waker().clone());
        }
        // The idle timer holds the same waker (it was polled with it, and again after every
        // reset, below), so it needs a poll only when it has fired: its state is one atomic
        // load, where a poll also goes through the timer's waker registration.
        if registered && !self.idle.is_elapsed() {
            return Poll::Pending;
        }
        while self.idle.as_mut().poll(cx).is_ready() {
            let due = after(self.last_answer, self.idle_timeout);
            if tokio::time::Instant::now() >= due {
                let idle = self.idle_timeout;
                return self.end(Status::deadline_exceeded(format!(
                    "stream idle: no message for {idle:?} (the server's stream idle timeout)"
                )));
            }
            self.idle.as_mut().reset(due);
        }
        Poll::Pending
    }
}

/// Scratch of the step, kept by a stream across its messages and by each worker thread across
/// the unary calls it answers (never state: each step starts fresh), so that a step at a
/// control rate allocates no scratch: a fresh one cost a 16-obstacle step 3 µs more.
pub(crate) struct Scratch {
    robot: Arc<RobotEntry>,
    data: StepData,
    /// The request's obstacles, converted into the same vector each time.
    obstacles: Vec<linkavoid::Obstacle>,
}

thread_local! {
    /// The scratch of the unary calls this thread answers (one at a time: a step does not
    /// yield).
    static UNARY_SCRATCH: std::cell::RefCell<Option<Scratch>> = const { std::cell::RefCell::new(None) };
    /// The decoded request of the unary call this thread answers, its buffers kept.
    static UNARY_FIELDS: std::cell::RefCell<crate::wire::StepFields> =
        std::cell::RefCell::new(crate::wire::StepFields::default());
    /// A step's output whose answer was written (`crate::codec`), its vectors' memory kept for
    /// this thread's next step: the answer travels to the encoder by value, so the output cannot
    /// stay in the stream's [`Scratch`]; the encoder runs on the thread that stepped (in the
    /// same poll), which takes it back here. It is memory only: a step overwrites all of it.
    static SPARE_OUTPUT: std::cell::Cell<Option<linkavoid::StepOutput>> =
        const { std::cell::Cell::new(None) };
}

/// Keeps `output`, whose answer was written, for this thread's next step to write into.
pub(crate) fn keep_output(output: linkavoid::StepOutput) {
    SPARE_OUTPUT.set(Some(output));
}

impl LinkAvoidanceService {
    /// A service over `robots` with `limits`.
    pub fn new(robots: BTreeMap<String, Arc<RobotEntry>>, limits: Limits) -> Self {
        let known = robots.keys().cloned().collect::<Vec<_>>().join(", ");
        Self {
            inner: Arc::new(Inner {
                robots,
                known,
                limits,
                in_flight: AtomicUsize::new(0),
                per_connection: Mutex::new(HashMap::new()),
                unsent: Mutex::new(Unsent::default()),
                stopping: tokio::sync::watch::Sender::new(false),
                heavy: Arc::new(Semaphore::new(
                    std::thread::available_parallelism()
                        .map_or(1, |n| n.get().saturating_sub(1))
                        .max(1),
                )),
                max_rollout_steps: max_rollout_steps(&limits),
            }),
        }
    }

    fn robot(&self, field: &'static str, name: &str) -> Result<&Arc<RobotEntry>, ServiceError> {
        self.inner
            .robots
            .get(name)
            .ok_or_else(|| ServiceError::UnknownRobot {
                field,
                name: shortened(name).into_owned(),
                known: self.inner.known.clone(),
            })
    }

    /// How long a call may compute: the time left to the client's deadline less a tenth of it
    /// (at least 5 ms: the timer's resolution, a busy machine's scheduling and the trip back,
    /// so that our DEADLINE_EXCEEDED reaches the client before its own deadline fires), or the
    /// server's request timeout, whichever is shorter.
    fn budget(&self, extensions: &tonic::Extensions) -> Duration {
        let server = self.inner.limits.request_timeout;
        match extensions.get::<crate::deadline::Deadline>() {
            Some(deadline) => {
                let left = deadline
                    .0
                    .saturating_duration_since(std::time::Instant::now());
                left.saturating_sub((left / 10).max(Duration::from_millis(5)))
                    .min(server)
            }
            None => server,
        }
    }

    /// The count of computations in flight of the connection from `address`.
    pub(crate) fn connection_share(&self, address: SocketAddr) -> Arc<ConnectionShare> {
        let mut shares = self
            .inner
            .per_connection
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(share) = shares.get(&address).and_then(Weak::upgrade) {
            return share;
        }
        let share = Arc::new(ConnectionShare {
            in_flight: AtomicUsize::new(0),
            inner: self.inner.clone(),
            address,
        });
        shares.insert(address, Arc::downgrade(&share));
        share
    }

    /// A slot for one computation of a call from `connection`: refused with
    /// `RESOURCE_EXHAUSTED` when the connection has its share in flight, or the server all.
    pub(crate) fn slot(&self, connection: Option<SocketAddr>) -> Result<OwnedSlot, ServiceError> {
        let connection = connection.map(|address| self.connection_share(address));
        self.admit(connection.as_deref())?;
        Ok(OwnedSlot {
            inner: self.inner.clone(),
            connection,
        })
    }

    /// [`Self::slot`] for a connection whose share is at hand, borrowing it.
    pub(crate) fn slot_of<'a>(
        &'a self,
        connection: Option<&'a ConnectionShare>,
    ) -> Result<Slot<'a>, ServiceError> {
        self.admit(connection)?;
        Ok(Slot {
            global: &self.inner.in_flight,
            connection: connection.map(|share| &share.in_flight),
        })
    }

    /// Counts one computation in the server's count and in `connection`'s, or neither. A call
    /// its connection refuses holds the server's count for an instant: another call may be
    /// refused at the server's limit meanwhile, never admitted over it.
    fn admit(&self, connection: Option<&ConnectionShare>) -> Result<(), ServiceError> {
        let limits = &self.inner.limits;
        if !take_one(&self.inner.in_flight, limits.max_concurrent_requests) {
            return Err(ServiceError::Busy {
                limit: limits.max_concurrent_requests,
            });
        }
        if let Some(share) = connection {
            if !take_one(&share.in_flight, limits.max_in_flight_per_connection) {
                self.inner.in_flight.fetch_sub(1, Ordering::Relaxed);
                return Err(ServiceError::ConnectionBusy {
                    limit: limits.max_in_flight_per_connection,
                });
            }
        }
        Ok(())
    }

    /// Claims `bytes` of the unsent-answer budget for an answer to `connection`, refused with
    /// `RESOURCE_EXHAUSTED` when the connection's share or the whole budget would be passed.
    pub(crate) fn claim_unsent(
        &self,
        connection: Option<SocketAddr>,
        bytes: usize,
    ) -> Result<UnsentAnswer, ServiceError> {
        let limits = &self.inner.limits;
        let mut unsent = self
            .inner
            .unsent
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if unsent.total + bytes > limits.max_unsent_answer_bytes {
            return Err(ServiceError::AnswersUnread {
                held: unsent.total,
                limit: limits.max_unsent_answer_bytes,
                whose: "",
            });
        }
        if let Some(address) = connection {
            let held = unsent.per_connection.get(&address).copied().unwrap_or(0);
            if held + bytes > limits.max_unsent_answer_bytes_per_connection {
                return Err(ServiceError::AnswersUnread {
                    held,
                    limit: limits.max_unsent_answer_bytes_per_connection,
                    whose: " by this connection",
                });
            }
            *unsent.per_connection.entry(address).or_insert(0) += bytes;
        }
        unsent.total += bytes;
        Ok(UnsentAnswer {
            _claim: Arc::new(UnsentClaim {
                inner: self.inner.clone(),
                connection,
                bytes,
            }),
        })
    }

    /// Begins shutdown: every open stream ends with `UNAVAILABLE` (a clean status the client can
    /// act on, e.g. by going to another replica) after the answer it is computing, and heavy
    /// work still queued is refused the same way.
    pub(crate) fn stop(&self) {
        self.inner.stopping.send_replace(true);
        self.inner.heavy.close();
    }

    /// The convex obstacles' points, counted before any hull is built (a hull costs about
    /// n log n, on the worker that answers steps).
    fn check_convex_points(&self, obstacles: &[pb::Obstacle]) -> Result<(), ServiceError> {
        let limit = self.inner.limits.max_convex_points;
        let points: usize = obstacles
            .iter()
            .map(|o| match &o.shape {
                Some(pb::obstacle::Shape::Convex(c)) => c.points.len() / 3,
                _ => 0,
            })
            .sum();
        if points > limit {
            return Err(ServiceError::TooLarge {
                field: "obstacles[].convex.points".into(),
                got: points,
                limit,
            });
        }
        Ok(())
    }

    /// `StreamJointVelocities` over the messages' bytes, as `crate::codec` hands them on.
    pub(crate) fn stream(
        &self,
        request: Request<Streaming<bytes::Bytes>>,
    ) -> Result<Response<OutboundStream>, Status> {
        let connection = request.remote_addr();
        let inbound = request
            .into_inner()
            .map(|message| message.map(Inbound::Bytes));
        Ok(Response::new(self.respond(connection, inbound)))
    }

    /// One response per inbound message, in order: the step's answer, or the error of a message
    /// that is refused or does not decode (the stream goes on); a transport error ends it.
    fn respond(
        &self,
        connection: Option<SocketAddr>,
        inbound: impl Stream<Item = Result<Inbound, Status>> + Send + 'static,
    ) -> OutboundStream {
        let service = self.clone();
        let mut scratch: Option<Scratch> = None;
        // Mapping the inbound stream keeps order and backpressure with no task or channel: each
        // response is computed when the transport asks for the next one. A message takes a slot
        // while it is computed only, so idle streams hold none; the connection's count is found
        // once, here.
        let mut fields = crate::wire::StepFields::default();
        let connection = connection.map(|address| self.connection_share(address));
        let outbound = inbound.map(move |message| {
            Ok(match message.map_err(map_transport_status)? {
                Inbound::Bytes(bytes) => {
                    service.answer_bytes(&bytes, &mut fields, &mut scratch, connection.as_deref())
                }
                other => Outbound::Message(service.answer_message(
                    other,
                    &mut scratch,
                    connection.as_deref(),
                )),
            })
        });
        Box::pin(GuardedStream::new(
            Box::pin(outbound),
            self.inner.stopping.subscribe(),
            self.inner.limits.stream_idle_timeout,
        ))
    }

    /// One step: the whole of `ComputeJointVelocities`, shared by the unary call, the batch and
    /// the stream.
    pub(crate) fn compute(
        &self,
        request: &pb::ComputeJointVelocitiesRequest,
        scratch: &mut Option<Scratch>,
    ) -> Result<pb::ComputeJointVelocitiesResponse, ServiceError> {
        let (output, robot) = self.compute_step(&StepRequest::from(request), scratch)?;
        Ok(convert::step_output_to_proto(output, &robot.model))
    }

    /// The step of a request decoded by prost or by `crate::wire`: every check in one order,
    /// whichever decoded it, so that both give the same answer and the same first error.
    pub(crate) fn compute_step(
        &self,
        request: &StepRequest<'_>,
        scratch: &mut Option<Scratch>,
    ) -> Result<(linkavoid::StepOutput, Arc<RobotEntry>), ServiceError> {
        let robot = self.robot("robot", request.robot)?;
        let limit = self.inner.limits.max_obstacles;
        let count = request.obstacles.len();
        if count > limit {
            return Err(ServiceError::TooManyObstacles { got: count, limit });
        }
        if let Obstacles::Messages(obstacles) = request.obstacles {
            self.check_convex_points(obstacles)?;
        }
        convert::joint_positions(&robot.name, &robot.model, request.q)?;
        let task = convert::task_from_view(request.task)?;
        let params = convert::params_from_proto(request.params, &robot.defaults)?;
        let scratch = match scratch {
            Some(s) if Arc::ptr_eq(&s.robot, robot) => s,
            _ => scratch.insert(Scratch {
                robot: robot.clone(),
                data: StepData::new(&robot.model),
                obstacles: Vec::new(),
            }),
        };
        let obstacles = match request.obstacles {
            Obstacles::Messages(obstacles) => {
                convert::obstacles_from_proto(obstacles, &mut scratch.obstacles)?;
                &scratch.obstacles
            }
            // Converted as they were decoded, their first refusal held back until here.
            Obstacles::Fields(fields) => fields.obstacles()?,
        };
        let input = StepInput {
            q: request.q,
            obstacles,
            task,
            params: &params,
            base_pose: convert::base_pose_from_view(request.base_pose)?,
            joint_velocity_limits: request.joint_velocity_limits,
        };
        let mut output = SPARE_OUTPUT.take().unwrap_or_default();
        if let Err(err) = linkavoid::step_into(&robot.model, &mut scratch.data, &input, &mut output)
        {
            keep_output(output);
            return Err(err.into());
        }
        Ok((output, robot.clone()))
    }
}

/// A step request as [`LinkAvoidanceService::compute_step`] takes it: borrowed from prost's
/// message or from the buffers of `crate::wire`.
pub(crate) struct StepRequest<'a> {
    pub(crate) robot: &'a str,
    pub(crate) q: &'a [f64],
    pub(crate) obstacles: Obstacles<'a>,
    pub(crate) task: convert::TaskView<'a>,
    pub(crate) params: Option<&'a pb::Params>,
    pub(crate) base_pose: Option<convert::PoseView<'a>>,
    pub(crate) joint_velocity_limits: &'a [f64],
}

/// The obstacles of a [`StepRequest`].
#[derive(Clone, Copy)]
pub(crate) enum Obstacles<'a> {
    /// prost's messages.
    Messages(&'a [pb::Obstacle]),
    /// The hand decoder's (never convex: it declines those).
    Fields(&'a crate::wire::StepFields),
}

impl Obstacles<'_> {
    fn len(&self) -> usize {
        match self {
            Obstacles::Messages(o) => o.len(),
            Obstacles::Fields(f) => f.obstacle_count(),
        }
    }
}

impl<'a> From<&'a pb::ComputeJointVelocitiesRequest> for StepRequest<'a> {
    fn from(request: &'a pb::ComputeJointVelocitiesRequest) -> Self {
        Self {
            robot: &request.robot,
            q: &request.q,
            obstacles: Obstacles::Messages(&request.obstacles),
            task: convert::TaskView::from(request.task.as_ref()),
            params: request.params.as_ref(),
            base_pose: request.base_pose.as_ref().map(convert::PoseView::from),
            joint_velocity_limits: &request.joint_velocity_limits,
        }
    }
}

/// One answer of the stream: a message, or a step's output that `crate::codec` encodes
/// straight into the frame (`crate::wire`).
pub(crate) enum Outbound {
    Message(pb::StreamJointVelocitiesResponse),
    Step {
        sequence: u64,
        output: linkavoid::StepOutput,
        robot: Arc<RobotEntry>,
    },
}

impl Outbound {
    /// As a message (for callers of the typed entry point).
    pub(crate) fn into_message(self) -> pb::StreamJointVelocitiesResponse {
        match self {
            Outbound::Message(m) => m,
            Outbound::Step {
                sequence,
                output,
                robot,
            } => pb::StreamJointVelocitiesResponse {
                sequence,
                result: Some(pb::stream_joint_velocities_response::Result::Response(
                    convert::step_output_to_proto(output, &robot.model),
                )),
            },
        }
    }
}

impl LinkAvoidanceService {
    /// `ComputeJointVelocities` from the request's bytes: decoded by hand (`crate::wire`) when
    /// it takes them, else by prost (whose refusal is `INVALID_ARGUMENT` with its reason, as the
    /// generated server's would be), then the same step as [`Self::compute`].
    pub(crate) fn compute_payload(
        &self,
        request: Request<bytes::Bytes>,
    ) -> Result<Response<crate::codec::StepAnswer>, Status> {
        use crate::codec::StepAnswer;
        use prost::Message;
        let connection = request.remote_addr();
        let bytes = request.get_ref();
        UNARY_FIELDS
            .with_borrow_mut(|fields| {
                UNARY_SCRATCH.with_borrow_mut(|scratch| {
                    if fields
                        .decode_request(bytes, self.inner.limits.max_obstacles)
                        .is_ok()
                    {
                        let _slot = self.slot(connection)?;
                        let (output, robot) = self.compute_step(&fields.view(), scratch)?;
                        return Ok(StepAnswer::Step { output, robot });
                    }
                    let message = pb::ComputeJointVelocitiesRequest::decode(bytes.as_ref())
                        .map_err(|e| ServiceError::Undecodable {
                            reason: e.to_string(),
                        })?;
                    let _slot = self.slot(connection)?;
                    self.compute(&message, scratch).map(StepAnswer::Message)
                })
            })
            .map(Response::new)
            .map_err(|e| {
                log_refusal("ComputeJointVelocities", &e);
                e.into()
            })
    }

    /// The answer to one stream message's bytes: decoded by hand (`crate::wire`) when it
    /// takes them, else by prost, then as [`Self::answer_message`].
    pub(crate) fn answer_bytes(
        &self,
        bytes: &[u8],
        fields: &mut crate::wire::StepFields,
        scratch: &mut Option<Scratch>,
        connection: Option<&ConnectionShare>,
    ) -> Outbound {
        if fields
            .decode_stream_message(bytes, self.inner.limits.max_obstacles)
            .is_err()
        {
            return Outbound::Message(self.answer_message(
                crate::codec::decode_with_prost(bytes),
                scratch,
                connection,
            ));
        }
        let sequence = fields.sequence;
        let result = if fields.has_request {
            self.slot_of(connection)
                .and_then(|_slot| self.compute_step(&fields.view(), scratch))
        } else {
            Err(request_required())
        };
        match result {
            Ok((output, robot)) => Outbound::Step {
                sequence,
                output,
                robot,
            },
            Err(err) => Outbound::Message(stream_error(sequence, &err)),
        }
    }

    /// The answer to one stream message decoded by prost (or found undecodable).
    pub(crate) fn answer_message(
        &self,
        message: Inbound,
        scratch: &mut Option<Scratch>,
        connection: Option<&ConnectionShare>,
    ) -> pb::StreamJointVelocitiesResponse {
        let (sequence, result) = match message {
            Inbound::Bytes(bytes) => {
                return self
                    .answer_bytes(
                        &bytes,
                        &mut crate::wire::StepFields::default(),
                        scratch,
                        connection,
                    )
                    .into_message()
            }
            Inbound::Undecodable { sequence, reason } => (
                sequence,
                // prost's text is bounded (the field names of the schema's nesting and a
                // fixed description), and the unary call gives it whole too.
                Err(ServiceError::Undecodable { reason }),
            ),
            Inbound::Message(message) => (
                message.sequence,
                match &message.request {
                    None => Err(request_required()),
                    Some(request) => self
                        .slot_of(connection)
                        .and_then(|_slot| self.compute(request, scratch)),
                },
            ),
        };
        match result {
            Ok(response) => pb::StreamJointVelocitiesResponse {
                sequence,
                result: Some(pb::stream_joint_velocities_response::Result::Response(
                    response,
                )),
            },
            Err(err) => stream_error(sequence, &err),
        }
    }

    /// Test and benchmark access to the stream's answering without a transport: the encoded
    /// `StreamJointVelocitiesResponse` to the encoded message `payload`, decoded by hand where
    /// the hand decoder takes it (`hand`) or by prost, on the buffers `stream` kept from the
    /// messages before (as a stream keeps them); and whether the hand decoder took it.
    #[doc(hidden)]
    pub fn answer_stream_payload(
        &self,
        payload: &[u8],
        hand: bool,
        stream: &mut StreamBuffers,
    ) -> (Vec<u8>, bool) {
        use prost::Message;
        let StreamBuffers { fields, scratch } = stream;
        if hand {
            let taken = fields
                .decode_stream_message(payload, self.inner.limits.max_obstacles)
                .is_ok();
            let mut bytes = Vec::new();
            crate::codec::encode_outbound(
                self.answer_bytes(payload, fields, scratch, None),
                &mut bytes,
            );
            (bytes, taken)
        } else {
            let message = crate::codec::decode_with_prost(payload);
            (
                self.answer_message(message, scratch, None).encode_to_vec(),
                false,
            )
        }
    }
}

/// What a stream keeps from one message to the next: the decoded request's buffers and the
/// step's scratch (for [`LinkAvoidanceService::answer_stream_payload`]).
#[doc(hidden)]
#[derive(Default)]
pub struct StreamBuffers {
    fields: crate::wire::StepFields,
    scratch: Option<Scratch>,
}

impl LinkAvoidanceService {
    /// Test access to `ComputeJointVelocities` without a transport: the encoded answer (or the
    /// status's code and message) to the encoded request `payload`, decoded by hand where the
    /// hand decoder takes it (`hand`) or by prost.
    #[doc(hidden)]
    pub fn answer_step_payload(
        &self,
        payload: &[u8],
        hand: bool,
    ) -> Result<Vec<u8>, (tonic::Code, String)> {
        use prost::Message;
        let mut bytes = Vec::new();
        if hand {
            let answer = self
                .compute_payload(Request::new(bytes::Bytes::copy_from_slice(payload)))
                .map_err(|s| (s.code(), s.message().to_string()))?;
            crate::codec::encode_step_answer(answer.into_inner(), &mut bytes);
        } else {
            let request = pb::ComputeJointVelocitiesRequest::decode(payload)
                .map_err(|e| (tonic::Code::InvalidArgument, e.to_string()))?;
            let answer = self
                .compute(&request, &mut None)
                .map_err(|e| (e.code(), e.to_string()))?;
            answer.encode(&mut bytes).expect("a growable buffer");
        }
        Ok(bytes)
    }
}

fn request_required() -> ServiceError {
    ServiceError::from(linkavoid::Error::invalid("request", "is required"))
}

/// A refused stream message's answer.
fn stream_error(sequence: u64, err: &ServiceError) -> pb::StreamJointVelocitiesResponse {
    log_refusal("StreamJointVelocities", err);
    pb::StreamJointVelocitiesResponse {
        sequence,
        result: Some(pb::stream_joint_velocities_response::Result::Error(
            pb::StreamError {
                code: err.code() as i32,
                message: err.to_string(),
            },
        )),
    }
}

/// The most steps a rollout may have under `limits`: its steps + 1 samples within
/// `max_dmp_samples`, and its answer within `max_message_bytes` (the size grows with the steps,
/// so a binary search finds the last that fits).
fn max_rollout_steps(limits: &Limits) -> usize {
    let fits = |steps: usize| {
        steps < limits.max_dmp_samples
            && convert::rollout_encoded_len(steps + 1) <= limits.max_message_bytes
    };
    let (mut fitting, mut too_many) = (0, limits.max_dmp_samples);
    if !fits(0) {
        return 0;
    }
    while too_many - fitting > 1 {
        let mid = fitting + (too_many - fitting) / 2;
        if fits(mid) {
            fitting = mid;
        } else {
            too_many = mid;
        }
    }
    fitting
}

/// Runs a computation that may take milliseconds (a DMP) off the async workers, on at most
/// `heavy` threads at once (so that the async workers, which answer the steps, keep a core),
/// answering `DEADLINE_EXCEEDED` when it outlasts `budget`. Work still queued at its deadline
/// never starts; work that started is given a `keep_going` to ask (the core asks it every
/// [`linkavoid::dmp::CHECK_EVERY`] samples or steps), which says no once the budget is spent or
/// the call was dropped (the client went away), so abandoned work ends within a millisecond
/// and gives its thread, its slot and its memory back.
async fn run_blocking<T: Send + 'static>(
    heavy: &Arc<Semaphore>,
    budget: Duration,
    work: impl FnOnce(&dyn Fn() -> bool) -> Result<T, ServiceError> + Send + 'static,
    rpc: &'static str,
) -> Result<Response<T>, Status> {
    let until = std::time::Instant::now() + budget;
    let abandoned = AbandonOnDrop(Arc::new(AtomicBool::new(false)));
    let flag = abandoned.0.clone();
    let heavy = heavy.clone();
    let queued_and_run = async move {
        let permit = heavy
            .acquire_owned()
            .await
            .map_err(|_| Status::unavailable(format!("{rpc}: the server is shutting down")))?;
        tokio::task::spawn_blocking(move || {
            let _permit = permit;
            work(&|| !flag.load(Ordering::Relaxed) && std::time::Instant::now() < until)
        })
        .await
        .map_err(|join| {
            tracing::error!(rpc, %join, "computation failed");
            Status::internal(format!("{rpc}: the computation failed"))
        })
    };
    let outcome = tokio::time::timeout(budget, queued_and_run).await;
    drop(abandoned);
    match outcome {
        Err(_) => Err(Status::deadline_exceeded(format!(
            "{rpc}: deadline of {budget:?} exceeded"
        ))),
        Ok(Err(status)) => Err(status),
        Ok(Ok(result)) => result.map(Response::new).map_err(|e| {
            log_refusal(rpc, &e);
            e.into()
        }),
    }
}

/// Sets its flag when dropped: when the call's future ends, answered or dropped.
struct AbandonOnDrop(Arc<AtomicBool>);

impl Drop for AbandonOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

fn log_refusal(rpc: &str, err: &ServiceError) {
    tracing::debug!(rpc, code = ?err.code(), %err, "request refused");
}

#[tonic::async_trait]
impl LinkAvoidance for LinkAvoidanceService {
    async fn compute_joint_velocities(
        &self,
        request: Request<pb::ComputeJointVelocitiesRequest>,
    ) -> Result<Response<pb::ComputeJointVelocitiesResponse>, Status> {
        let _slot = self.slot(request.remote_addr())?;
        UNARY_SCRATCH
            .with_borrow_mut(|scratch| self.compute(request.get_ref(), scratch))
            .map(Response::new)
            .map_err(|e| {
                log_refusal("ComputeJointVelocities", &e);
                e.into()
            })
    }

    type StreamJointVelocitiesStream = ResponseStream;

    /// Served through `crate::codec` (which decodes the payloads itself); this typed entry
    /// point answers the same way for callers that hold decoded messages.
    async fn stream_joint_velocities(
        &self,
        request: Request<Streaming<pb::StreamJointVelocitiesRequest>>,
    ) -> Result<Response<Self::StreamJointVelocitiesStream>, Status> {
        let connection = request.remote_addr();
        let inbound = request
            .into_inner()
            .map(|message| message.map(Inbound::Message));
        let outbound = self
            .respond(connection, inbound)
            .map(|answer| answer.map(Outbound::into_message));
        Ok(Response::new(Box::pin(outbound)))
    }

    async fn list_robots(
        &self,
        _request: Request<pb::ListRobotsRequest>,
    ) -> Result<Response<pb::ListRobotsResponse>, Status> {
        let robots = self
            .inner
            .robots
            .values()
            .map(|r| self.describe(r))
            .collect();
        Ok(Response::new(pb::ListRobotsResponse { robots }))
    }

    async fn get_robot(
        &self,
        request: Request<pb::GetRobotRequest>,
    ) -> Result<Response<pb::Robot>, Status> {
        let robot = self.robot("name", &request.get_ref().name)?;
        Ok(Response::new(self.describe(robot)))
    }

    async fn fit_dmp(
        &self,
        request: Request<pb::FitDmpRequest>,
    ) -> Result<Response<pb::FitDmpResponse>, Status> {
        let slot = self.slot(request.remote_addr())?;
        let budget = self.budget(request.extensions());
        let service = self.clone();
        let request = request.into_inner();
        run_blocking(
            &self.inner.heavy,
            budget,
            move |keep_going| {
                let _slot = slot;
                service.fit_dmp_now(&request, keep_going)
            },
            "FitDmp",
        )
        .await
    }

    async fn rollout_dmp(
        &self,
        request: Request<pb::RolloutDmpRequest>,
    ) -> Result<Response<pb::RolloutDmpResponse>, Status> {
        let connection = request.remote_addr();
        let slot = self.slot(connection)?;
        let budget = self.budget(request.extensions());
        let service = self.clone();
        let request = request.into_inner();
        let (answer, claim) = run_blocking(
            &self.inner.heavy,
            budget,
            move |keep_going| {
                let _slot = slot;
                service.rollout_dmp_now(&request, connection, keep_going)
            },
            "RolloutDmp",
        )
        .await?
        .into_inner();
        let mut response = Response::new(answer);
        response.extensions_mut().insert(claim);
        Ok(response)
    }

    async fn compute_joint_velocities_batch(
        &self,
        request: Request<pb::ComputeJointVelocitiesBatchRequest>,
    ) -> Result<Response<pb::ComputeJointVelocitiesBatchResponse>, Status> {
        self.compute_batch(request).await
    }
}

impl LinkAvoidanceService {
    fn fit_dmp_now(
        &self,
        request: &pb::FitDmpRequest,
        keep_going: &dyn Fn() -> bool,
    ) -> Result<pb::FitDmpResponse, ServiceError> {
        let limit = self.inner.limits.max_dmp_samples;
        let samples: usize = request.demonstrations.iter().map(|d| d.times.len()).sum();
        if samples > limit {
            return Err(ServiceError::TooLarge {
                field: "demonstrations".into(),
                got: samples,
                limit,
            });
        }
        let demonstrations = request
            .demonstrations
            .iter()
            .enumerate()
            .map(|(i, d)| convert::demonstration_from_proto(i, d))
            .collect::<Result<Vec<_>, _>>()?;
        let params = convert::dmp_params_from_proto(request.params.as_ref())?;
        let dmp = Dmp::fit_many_until(&demonstrations, &params, keep_going)?
            .ok_or(ServiceError::Abandoned)?;
        Ok(pb::FitDmpResponse {
            dmp: Some(convert::dmp_to_proto(&dmp)),
        })
    }

    fn rollout_dmp_now(
        &self,
        request: &pb::RolloutDmpRequest,
        connection: Option<SocketAddr>,
        keep_going: &dyn Fn() -> bool,
    ) -> Result<(pb::RolloutDmpResponse, UnsentAnswer), ServiceError> {
        let limits = &self.inner.limits;
        if request.obstacles.len() > limits.max_obstacles {
            return Err(ServiceError::TooManyObstacles {
                got: request.obstacles.len(),
                limit: limits.max_obstacles,
            });
        }
        self.check_convex_points(&request.obstacles)?;
        let dmp = convert::dmp_from_proto(request.dmp.as_ref())?;
        let movement = match &request.movement {
            Some(m) => convert::movement_from_proto("movement", m)?,
            None => *dmp.demonstration(),
        };
        let coupling = convert::coupling_from_proto(request.coupling.as_ref())?;
        let obstacles = request
            .obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let obstacle = convert::obstacle_from_proto(i, o)?;
                obstacle.validate(i)?;
                Ok(SphereObstacle::from_obstacle(&obstacle))
            })
            .collect::<Result<Vec<_>, linkavoid::Error>>()?;
        let dt = request.dt;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(
                linkavoid::Error::invalid("dt", format!("must be positive, got {dt:?}")).into(),
            );
        }
        let steps = if request.steps == 0 {
            // ceil(tau / dt), computed in f64 and bounded before the cast.
            (movement.tau / dt).ceil().min(usize::MAX as f64) as usize
        } else {
            request.steps as usize
        };
        let most_steps = self.inner.max_rollout_steps;
        if steps > most_steps {
            return Err(ServiceError::TooLarge {
                field: "steps".into(),
                got: steps,
                limit: most_steps,
            });
        }
        // The answer's memory is claimed before it is made, and held until it is sent.
        let claim = self.claim_unsent(connection, convert::rollout_encoded_len(steps + 1))?;
        let rollout = dmp
            .rollout_until(&movement, &coupling, &obstacles, dt, steps, keep_going)?
            .ok_or(ServiceError::Abandoned)?;
        Ok((convert::rollout_to_proto(rollout), claim))
    }

    fn describe(&self, robot: &RobotEntry) -> pb::Robot {
        convert::robot_to_proto(
            &robot.name,
            &robot.model,
            &robot.defaults,
            self.inner.limits.max_obstacles,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A connection's calls and streams share one count, which leaves the map with the last of
    /// them; the connection's limit holds across them, and a slot given back is counted back.
    #[test]
    fn a_connection_s_count_is_shared_and_goes_with_its_last_holder() {
        let limits = Limits {
            max_in_flight_per_connection: 2,
            ..Limits::default()
        };
        let service = LinkAvoidanceService::new(BTreeMap::new(), limits);
        let address: SocketAddr = "127.0.0.1:4000".parse().expect("an address");
        let stream = service.connection_share(address);
        let call = service.connection_share(address);
        assert!(Arc::ptr_eq(&stream, &call));
        let first = service.slot_of(Some(&stream)).expect("a first slot");
        let second = service.slot(Some(address)).expect("a second slot");
        let refused = service.slot_of(Some(&call)).err().expect("over the limit");
        assert!(matches!(refused, ServiceError::ConnectionBusy { limit: 2 }));
        drop(first);
        let third = service
            .slot_of(Some(&call))
            .expect("a slot given back is free again");
        drop((second, third));
        drop(call);
        assert_eq!(service.inner.per_connection.lock().unwrap().len(), 1);
        drop(stream);
        assert!(service.inner.per_connection.lock().unwrap().is_empty());
        // A new share after the last went is a fresh count.
        let again = service.connection_share(address);
        assert_eq!(again.in_flight.load(Ordering::Relaxed), 0);
    }
}
