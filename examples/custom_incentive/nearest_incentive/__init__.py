"""A downstream incentive in a few lines: weight = 1 / (1 + travel time), feasible edges only."""

import numpy as np

from mrta import IncentiveModel
from mrta.hookspecs import hookimpl


class NearestIncentive(IncentiveModel):
    name = "nearest"

    def weights(self, state):
        travel = state.arrival - state.robot_next_time[:, None]  # s
        return np.where(state.feasible, 1.0 / (1.0 + travel), 0.0)


@hookimpl
def register_incentives(register):
    register("nearest", NearestIncentive)
