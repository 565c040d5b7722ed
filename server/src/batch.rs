//! `ComputeJointVelocitiesBatch`: many steps in one call, each answered exactly as
//! `ComputeJointVelocities` answers it (the same [`LinkAvoidanceService::compute`]), a refused
//! request getting its error in its own slot. Batches of [`PARALLEL_FROM`] or more are computed
//! off the async workers, split over the machine's cores. The answer counts against the
//! unsent-answer budget until it is sent.

use std::num::NonZeroUsize;

use linkavoid_proto::v1 as pb;
use tonic::{Request, Response, Status};

use crate::service::{LinkAvoidanceService, Scratch};
use crate::status::ServiceError;

/// Most requests in one batch; past it the whole call is `RESOURCE_EXHAUSTED` (the message size
/// limit bounds a batch too: about 20 000 requests of one obstacle fit in 4 MiB).
pub const MAX_BATCH: usize = 16_384;

/// Batches from this size on are computed on blocking threads, one chunk per core; a smaller one
/// (tens of microseconds) is computed in the handler.
pub const PARALLEL_FROM: usize = 32;

impl LinkAvoidanceService {
    /// The whole of `ComputeJointVelocitiesBatch`.
    pub(crate) async fn compute_batch(
        &self,
        request: Request<pb::ComputeJointVelocitiesBatchRequest>,
    ) -> Result<Response<pb::ComputeJointVelocitiesBatchResponse>, Status> {
        let connection = request.remote_addr();
        let _slot = self.slot(connection)?;
        let requests = request.into_inner().requests;
        if requests.len() > MAX_BATCH {
            return Err(ServiceError::TooLarge {
                field: "requests".into(),
                got: requests.len(),
                limit: MAX_BATCH,
            }
            .into());
        }
        let results = if requests.len() < PARALLEL_FROM {
            self.compute_all(&requests)
        } else {
            let service = self.clone();
            tokio::task::spawn_blocking(move || service.compute_in_parallel(&requests))
                .await
                .map_err(|join| {
                    tracing::error!(%join, "batch computation failed");
                    Status::internal("ComputeJointVelocitiesBatch: the computation failed")
                })?
        };
        let answer = pb::ComputeJointVelocitiesBatchResponse { results };
        // A large batch's answer (up to the message limit) counts against the unsent-answer
        // budget as a rollout's does, held until the transport has taken it; its size is known
        // only once computed (each step's answer has as many active points as it found).
        let claim = self
            .claim_unsent(connection, prost::Message::encoded_len(&answer))
            .inspect_err(|e| tracing::debug!(%e, "batch answer refused"))?;
        let mut response = Response::new(answer);
        response.extensions_mut().insert(claim);
        Ok(response)
    }

    /// Every request in turn, on one scratch (as a stream keeps one).
    fn compute_all(
        &self,
        requests: &[pb::ComputeJointVelocitiesRequest],
    ) -> Vec<pb::BatchStepResult> {
        let mut scratch: Option<Scratch> = None;
        requests
            .iter()
            .map(|request| batch_result(self.compute(request, &mut scratch)))
            .collect()
    }

    /// The requests in one contiguous chunk per core, the answers in the requests' order.
    fn compute_in_parallel(
        &self,
        requests: &[pb::ComputeJointVelocitiesRequest],
    ) -> Vec<pb::BatchStepResult> {
        let threads = std::thread::available_parallelism().map_or(1, NonZeroUsize::get);
        let chunk = requests.len().div_ceil(threads).max(1);
        std::thread::scope(|scope| {
            let workers: Vec<_> = requests
                .chunks(chunk)
                .map(|part| scope.spawn(move || self.compute_all(part)))
                .collect();
            workers
                .into_iter()
                .flat_map(|worker| {
                    worker
                        .join()
                        .unwrap_or_else(|p| std::panic::resume_unwind(p))
                })
                .collect()
        })
    }
}

/// One request's answer or refusal.
fn batch_result(
    result: Result<pb::ComputeJointVelocitiesResponse, ServiceError>,
) -> pb::BatchStepResult {
    use pb::batch_step_result::Result as Slot;
    pb::BatchStepResult {
        result: Some(match result {
            Ok(response) => Slot::Response(response),
            Err(err) => {
                tracing::debug!(code = ?err.code(), %err, "batch request refused");
                Slot::Error(pb::StreamError {
                    code: err.code() as i32,
                    message: err.to_string(),
                })
            }
        }),
    }
}
