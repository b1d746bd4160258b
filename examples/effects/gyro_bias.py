"""A user-written effect: a constant bias of the onboard yaw-rate sensor.

Select it with ``bayes-sideswipe check --effects examples/effects/gyro_bias.py``.
An effect file defines ``EFFECT`` (or a list ``EFFECTS``): an object with a
``name``, a ``stage``, ``params`` (a tuple of ``Param``) and a pure JAX
``apply``. This one acts at the measurement stage, so ``apply`` gets a
``Measured`` (the PIM result and the dict of channels) and returns the channels.
"""

import numpyro.distributions as dist

from bayes_sideswipe.effects import Param


class GyroBias:
    name = "gyro_bias"
    stage = "measurement"
    params = (Param("bias", "rad/s", dist.Normal(0.0, 0.2), null=0.0, low=-1.0, high=1.0,
                    doc="constant offset of the yaw-rate sensor's post-impact reading"),)

    def apply(self, measured, p):
        channels = dict(measured.channels)
        channels["gyro_omega"] = channels["gyro_omega"] + p["bias"]
        return channels


EFFECT = GyroBias()
