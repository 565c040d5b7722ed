//! The client's deadline (its `grpc-timeout` header), kept for the handlers and enforced with
//! `DEADLINE_EXCEEDED`.
//!
//! tonic enforces the header itself too, around every layer of ours: when the answer is not
//! ready by then it answers `CANCELLED` ("Timeout expired"), not the `DEADLINE_EXCEEDED` gRPC
//! defines, e.g. for a unary step whose deadline is shorter than the time its message takes to
//! arrive. [`DeadlineLayer`] starts its clock before tonic's and is polled before tonic's timer,
//! so the call is always answered `DEADLINE_EXCEEDED` first.

use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use tonic::codegen::http;

/// When the client's deadline falls, in the request's extensions for the handlers (tonic keeps
/// `grpc-timeout` out of their metadata).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Deadline(pub(crate) Instant);

/// Records each request's [`Deadline`] and answers `DEADLINE_EXCEEDED` when the response (its
/// headers: a stream's messages are not cut) is not ready by then. A deadline already passed
/// on arrival is answered so without calling the handler's work.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct DeadlineLayer;

impl<S> tower::Layer<S> for DeadlineLayer {
    type Service = Deadlines<S>;

    fn layer(&self, inner: S) -> Deadlines<S> {
        Deadlines { inner }
    }
}

/// The service of [`DeadlineLayer`].
#[derive(Debug, Clone)]
pub(crate) struct Deadlines<S> {
    inner: S,
}

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send>>;

impl<S, B, R> tower::Service<http::Request<B>> for Deadlines<S>
where
    S: tower::Service<http::Request<B>, Response = http::Response<R>>,
    S::Future: Send + 'static,
    R: Default + Send + 'static,
{
    type Response = http::Response<R>;
    type Error = S::Error;
    type Future = BoxFuture<Result<http::Response<R>, S::Error>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut request: http::Request<B>) -> Self::Future {
        let received = Instant::now();
        let timeout = request
            .headers()
            .get("grpc-timeout")
            .and_then(|v| v.to_str().ok())
            .and_then(parse_grpc_timeout);
        let deadline = timeout.and_then(|t| received.checked_add(t));
        if let Some(at) = deadline {
            request.extensions_mut().insert(Deadline(at));
        }
        let response = self.inner.call(request);
        let (Some(at), Some(timeout)) = (deadline, timeout) else {
            return Box::pin(response);
        };
        Box::pin(async move {
            let mut response = std::pin::pin!(response);
            let mut timer = std::pin::pin!(tokio::time::sleep_until(at.into()));
            std::future::poll_fn(|cx| {
                // The clock first: an answer not ready at the deadline is not given after it.
                if Instant::now() >= at || timer.as_mut().poll(cx).is_ready() {
                    return Poll::Ready(Ok(deadline_exceeded(timeout)));
                }
                response.as_mut().poll(cx)
            })
            .await
        })
    }
}

fn deadline_exceeded<R: Default>(timeout: Duration) -> http::Response<R> {
    tonic::Status::deadline_exceeded(format!(
        "the client's deadline of {timeout:?} passed before the answer was ready"
    ))
    .into_http()
}

/// The `grpc-timeout` header (`<digits><unit>`, unit one of H M S m u n), as a duration.
pub(crate) fn parse_grpc_timeout(value: &str) -> Option<Duration> {
    let (digits, unit) = value.split_at(value.len().checked_sub(1)?);
    let amount: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(amount.saturating_mul(3600)),
        "M" => Duration::from_secs(amount.saturating_mul(60)),
        "S" => Duration::from_secs(amount),
        "m" => Duration::from_millis(amount),
        "u" => Duration::from_micros(amount),
        "n" => Duration::from_nanos(amount),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeouts_parse_in_every_unit() {
        assert_eq!(parse_grpc_timeout("20m"), Some(Duration::from_millis(20)));
        assert_eq!(parse_grpc_timeout("3S"), Some(Duration::from_secs(3)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("7u"), Some(Duration::from_micros(7)));
        assert_eq!(parse_grpc_timeout("9n"), Some(Duration::from_nanos(9)));
        assert_eq!(parse_grpc_timeout("5x"), None);
        assert_eq!(parse_grpc_timeout(""), None);
        assert_eq!(parse_grpc_timeout("m"), None);
    }
}
