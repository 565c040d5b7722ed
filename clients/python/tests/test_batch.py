"""`ComputeJointVelocitiesBatch`: one call of B steps answers as B single calls, bit for bit."""

from __future__ import annotations

import grpc
import numpy as np
import pytest
from test_agreement import COUNT, make_cases
from test_inprocess import differences

from linkavoid import Client, Controller, InvalidArgumentError, ResourceExhaustedError, Sphere
from linkavoid._proto.v1 import linkavoid_pb2 as pb
from linkavoid._proto.v1 import linkavoid_pb2_grpc as pb_grpc
from linkavoid.client import batch_request_to_proto
from linkavoid.reference import ReferenceModel

Q = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.9, 0.0])


@pytest.fixture(scope="module")
def arms(reference_model: ReferenceModel):
    cases = make_cases(reference_model, COUNT)
    qs = np.array([c.q for c in cases])
    goals = np.array([c.goal if c.goal is not None else [0.4, 0.1, 0.5] for c in cases])
    return qs, [c.obstacles for c in cases], goals, next(c.params for c in cases if c.params)


@pytest.mark.parametrize("count", [1, 64, 300])
def test_a_batch_answers_as_single_calls(
    arms, client: Client, controller: Controller, count: int
) -> None:
    qs, obstacles, goals, params = arms
    qs, obstacles, goals = qs[:count], obstacles[:count], goals[:count]
    batch = client.step_many(qs, obstacles, goals=goals, params=params)
    local = controller.step_many(qs, obstacles, goals=goals, params=params)
    assert len(batch) == count
    for i in range(count):
        single = client.step(qs[i], obstacles[i], goal=goals[i], params=params)
        assert not differences(batch[i], single), i
        assert not differences(batch[i], local[i]), i


def test_a_refused_request_gets_its_error_in_its_slot(server, client: Client) -> None:
    qs = np.tile(Q, (40, 1))
    qs[5, 3] = np.nan
    request = batch_request_to_proto(
        "iiwa14",
        qs,
        [[Sphere([0.4, 0.0, 0.5], 0.05)]] * 40,
        None,
        np.tile([0.4, 0, 0.5], (40, 1)),
        None,
    )
    request.requests[9].robot = "nonesuch"
    with grpc.insecure_channel(server.target) as channel:
        response = pb_grpc.LinkAvoidanceStub(channel).ComputeJointVelocitiesBatch(request)
    assert len(response.results) == 40
    assert response.results[5].error.code == grpc.StatusCode.INVALID_ARGUMENT.value[0]
    assert response.results[5].error.message.startswith("q[3]: must be finite")
    assert response.results[9].error.code == grpc.StatusCode.NOT_FOUND.value[0]
    served = [r for k, r in enumerate(response.results) if k not in (5, 9)]
    assert all(r.HasField("response") and len(r.response.qdot) == 7 for r in served)
    with pytest.raises(InvalidArgumentError) as caught:
        client.step_batch_request(request)
    assert caught.value.field == "arms[5].q[3]"


def test_too_many_requests_is_resource_exhausted(client: Client) -> None:
    request = pb.ComputeJointVelocitiesBatchRequest(
        requests=[pb.ComputeJointVelocitiesRequest(robot="iiwa14")] * 16_385
    )
    with pytest.raises(ResourceExhaustedError, match="requests: 16385 exceeds the limit of 16384"):
        client.step_batch_request(request)
