"""`velkin up --controller-flags '--jerk-limits J'` with real processes in lockstep: the Panda's
tool commanded from rest, then reversed and turned, then stopped; every reference the controller
published keeps its jerk (the second difference of its joint velocities over a period squared)
within J, reaches each command, and the arm (pybullet's measured joint velocities, Pinocchio's
Jacobian) is never faster than 1.01 times the command. The recording keeps the limits (the
controller's gains reply, ReferenceLimits), and `velkin resim` runs under them, to the bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from stacks import background_up, run_velkin

from velkin.recording.mcap_io import load_run
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.collect import Collector
from velkin.scenarios.resim import recorded_limit_flags
from velkin.scenarios.sim_clock import SimClock
from velkin.schemas import controller as control
from velkin.transport.rpc import call
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import wait_for_services

JERK = 50.0
TWISTS = ((0.0, 0.05, 0.0), (0.0, -0.05, 0.02), (0.0, 0.0, 0.0))
HELD_S = 0.6


def test_jerk_limits_given_to_velkin_up_hold_on_every_reference(tmp_path: Path) -> None:
    flags = ("--robot", "panda", "--controller-flags", f"--jerk-limits {JERK:g}")
    recording = tmp_path / "run.mcap"
    with background_up(
        tmp_path, *flags, "--log-dir", str(tmp_path), "--record", str(recording)
    ) as up:
        ns = "panda"
        with open_session(ZenohOptions(namespace=ns, connect=(up.endpoint,))) as session:
            wait_for_services(session, ns, ["sim", "kinematics", "controller"], timeout_s=30)
            collector = Collector(session, ns)
            clock = SimClock(session, ns, collector)
            start, ends = clock.stand(), []
            for k, (vx, vy, vz) in enumerate(TWISTS):
                given = control.EndEffectorVelocityCommand(vx=vx, vy=vy, vz=vz, wx=0, wy=0, wz=0)
                call(session, ns, control.END_EFFECTOR_VELOCITY, given)
                ends.append(start + (k + 1) * HELD_S)
                clock.advance_to(ends[-1])
            clock.release()
            collector.collect()
    references = sorted(collector.references, key=lambda r: r.seq)
    assert [r.seq for r in references] == list(range(references[0].seq, references[-1].seq + 1))
    velocity = np.array([r.joint_velocity for r in references])
    jerk = np.abs(np.diff(velocity, 2, axis=0)).max() / 1e-3**2
    print(f"\nthe Panda's reference jerk at most {jerk:.3f} (limit {JERK:g})")
    assert jerk <= JERK * (1.0 + 1e-6)
    assert any("jerk_limit" in r.limiters for r in references)
    body = RigidBody(RobotChoice("panda").model())
    asked = [float(np.linalg.norm(t)) for t in TWISTS]
    asked[-1] = asked[-2]  # a stop: never faster than the tool was going
    for twist, end, bound in zip(TWISTS, ends, asked, strict=True):
        last = max((r for r in references if r.sim_time_s < end), key=lambda r: r.seq)
        assert last.end_effector_velocity is not None
        assert np.allclose(last.end_effector_velocity, twist, atol=1e-4)
        states = [s for s in collector.states if end - HELD_S <= s.sim_time_s < end]
        fastest = max(
            float(np.linalg.norm(body.jacobian(np.array(s.position))[:3] @ s.velocity))
            for s in states
        )
        assert fastest <= 1.01 * bound, twist
    recorded = load_run(recording).metadata
    assert recorded_limit_flags(recorded)[2:] == ("--jerk-limits", ",".join(["50.0"] * 7))
    again = run_velkin("resim", str(recording), "--output-dir", str(tmp_path / "re"), timeout_s=240)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "largest difference: 0; identical" in again.stdout
