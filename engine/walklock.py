"""Foot locking of a batch of a walk's frames: ankle targets for standing, rolling-off and landing feet, the body
lowered so the legs reach them, swing feet kept over the ground, then two-bone leg IK (engine.footlock)."""

# A standing foot's target is geometric (its lowest contact point on the footprint's
# ground, over the footprint while flat, rolling about the heel of the flat foot while the toe is up after
# a heel strike and about the ball as the heel rises) using the blend's foot rotations; on a slope
# (Footstep.slope, from the terrain under the sole) the standing and landing foot are tilted onto the
# plane about the ankle, which stays over the footprint. The rolling-off foot continues from where it
# stood, never below that footprint's plane, turning about its toe joint, then its toe tip, which stay put
# (within the leg's reach; a leg held straighter than its blend's lifts its ankle as toe-off nears); the
# landing foot is moved onto its footprint's position and yaw by the time its heel comes down, which then stays
# where it came down. Weights and offsets fade; standing, landing
# and rolling-off legs are kept within reach by lowering the root smoothly (a
# landing leg reaching no further than the blend's; by MAX_DROP_OF_LEG at most, beyond which the leg
# straightens softly and falls short); swing legs reach softly, and swing feet are lifted over the terrain
# (near a step's edge a foot rises before it moves on, and comes over it before it drops; toes standing in the
# riser ahead draw back out of it as the heel rises; the depth a foot stands in on its own footprint is left to
# it), or without one kept above the footprints' level; either way a foot stepping down from where it did not
# come up to is brought down from the path its blend takes off a step above. A step whose length the library
# clamped (a sidestep, a step back, a long stride) has its body and swing foot carried on toward its footprints,
# and the step after it from the footprint it leaves; one whose width it clamped has its body carried across.
# engine.walk prepares what this starts from: each foot as blended and placed, the landings' corrections and the
# lock weights.

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from . import quat
from .easing import smoothstep
from .feet import sole_points
from .footlock import (FootTarget, Leg, legs_transforms, lock_legs, rise_limited_segments, smooth_lift_segments,
                       spread_ascent_segments, spread_descent_segments)
from .kinematics import rotate_fixed, segment_closest
from .gait import FEET, other_foot, step_footprints

if TYPE_CHECKING:  # the walk's batch views, made by engine.walk
    from .walk import BatchRows, JoinState, StepBatch

# A swing foot's contact points keep this far over the terrain, or without one over the floor in flight: people
# clear the ground by 1-2 cm at the toe (at 5 mm the curve's toes looked to scuff it)
SWING_CLEARANCE_M = 0.012
# Over a terrain a swing foot's lift comes ahead of the need, rising at most this fast (m/s), from nothing where its
# step begins: lifted just as needed, a foot leaving a steep turning climb rose 24 cm in four frames and the knee
# turned at 830-990 deg/s (now 380; at 1 m/s 560-690, at 0.3 m/s 480-860)
LIFT_RISE_M_S = 0.5
# A rolling-off foot's pivot is let go by this share of its swing from toe-off (FootLocking._pivot_pinned; a landing's
# lock fades in over 0.4 of it at most); a step carried on toward its footprints holds it until the tip rises this far,
# or this long after toe-off
TOE_OFF_RELEASE_SWING = 0.6
TOE_OFF_HOLD_M, TOE_OFF_HOLD_S = 0.012, 0.1
LANDED_DEPTH_FROM = 0.25  # the depth a landed foot will stand in is left to it from this far into its landing fade
APPROACH_S = 0.25  # near a step's edge a swing foot is held back this long after toe-off, or comes early this long
APPROACH_SHARES = (0.0, 0.25, 0.5, 0.75, 1.0)  # before heel strike, by the first of these shares of its way that clears it
BACK_OUT_M = tuple(0.01 * k for k in range(13))  # how far a foot may draw its toes back out of a riser
# ... leaving them at most this much deeper in it than the best would: the swing lift takes a few centimetres out
# more smoothly than the last centimetres of drawing back (tight stairs' climbs: median 612 -> 578 deg/s)
BACK_OUT_SLACK_M = 0.05
CLEAR_START_RISE_M = 0.05  # a walk's first trailing foot starts where the ground is no higher above the first footprint ...
CLEAR_START_TRIES = 11  # ... trying this many places from where its blend starts it to CLEAR_START_AHEAD_M past
CLEAR_START_AHEAD_M = 0.15  # the first footprint's level
CLEAR_START_SOLE_M = (-0.08, 0.22, 0.05)  # the ground under the foot: from behind its ankle to ahead of it, and to each side
CLAMP_RETARGET_M = 0.05  # a clamped step is retargeted onto its footprints in full from this far off (FootLocking.footprint_offsets)
CLEARANCE_IN_S = 0.1  # without a terrain, a swing foot's clearance over the floor grows in over this long after toe-off
# ... or by the time its ankle has gone this far (m), if sooner: a short clamped step carried over from a long one swings
# its foot fast from toe-off, and its toe tip skimmed the floor at 2-3 mm for 3-5 cm at up to 2.7 m/s
CLEARANCE_IN_M = 0.03
# Shares of the swing: a foot flying too high comes down over the first, and is let go from the second (over a
# terrain the third) to the landing (FootLocking._descent_excess)
DESCENT_GROW, DESCENT_RELEASE, DESCENT_RELEASE_TERRAIN = 0.3, 0.55, 0.3
CLEAR_OF_FOOT_M = 0.10  # a swing foot's sole passes at least this far from the standing foot's ...
CLEAR_OF_SHIN_M = 0.08  # ... and this far from its shin (as lines: sole axes this far apart leave about 1 cm between feet)
SOFT_REACH_M = 0.02  # swing legs approach full extension softly over the last this-many metres
LIFT_OFF_CUT_M = 0.03  # a held rolling-off foot the leg falls this far short of lifts toward the hip (_within_reach)
TOE_OFF_NEAREST_S = 0.1  # ... and however far, more and more from this long before toe-off
# ... (and the toe-off lift below) grown in over this long from the step's start at the least, where toe-off comes
# sooner (an imported step's, as its stance foot settles): at once, the straight trailing leg of a climb jumped at the
# join; over ROLL_OFF_MIN_S (0.1 s), a stride longer than the library's held its trailing knee straight longer, and
# it bent at 847-1,012 deg/s at the joins (699-818 over this long)
TOE_OFF_IN_S = 0.05
# ... and a leg straighter than its blend's lifts its ankle (by TOE_OFF_LIFT_M at most) for its hip distance to come
# this much nearer the blend's: its knee bends on as it lifts off (_toe_off_lift; 2 cm: tight climbs at 120 fps,
# median 598 deg/s, 544 now; 4 cm: 514, and narrow walks' worst 655 -> 683)
TOE_OFF_BEND_M, TOE_OFF_LIFT_M = 0.03, 0.045
TOUCHDOWN_IN_S = 0.1  # a landing heel makes up the way its blend goes on after touchdown over this long before it
REACH_FRACTION = 0.995  # a standing leg straightens at most this far; beyond it the root is lowered ...
MAX_DROP_OF_LEG = 0.35  # ... by at most this share of the straight leg (a deep lunge); beyond it the leg falls short


class FootprintOffsets(NamedTuple):
    """How far (S, 3; world) each step's footprints lie from where its clamped blend puts them, as far as the
    lock carries its body and swing foot on toward them (FootLocking.footprint_offsets)."""
    left: np.ndarray  # the footprint the step leaves ...
    landed: np.ndarray  # ... and the one it lands on: the body and the swing foot go on toward them
    body_left: np.ndarray  # the same, and across where the width was clamped: the body goes on toward these
    body_landed: np.ndarray

    def any(self) -> bool:
        return bool(np.any(self.body_left) or np.any(self.body_landed))


class FootLocking:
    """The locking stage of one walk: its skeleton and legs, frame rate, terrain (or None) and footsteps (the
    walk's own list, which grows as footsteps are added)."""

    def __init__(self, skeleton, legs: dict[str, Leg], fps: float, terrain, footsteps: list):
        self.skeleton, self.legs, self.fps, self.terrain, self.footsteps = skeleton, legs, float(fps), terrain, footsteps
        self._retargeted = {}  # footstep index -> how much of its step's clamped length was retargeted (footprint_offsets)
        self._params = {}  # footstep index -> its step's parameters (the clamped ones over those asked for)
        self._across = {}  # footstep index -> how far (3,) it lies across its step from where its clamped width puts it
        self._wider = {}  # footstep index -> its step was asked wider than its width was clamped to (its swing foot goes across too)

    def lock(self, batch: StepBatch, rows: BatchRows, feet, landings, state: JoinState, root_out, rot_out, weight, w_off, w_on, w_down,
             roll_in, fade_in, raw_rot, clamp, drop_before_closing: float):
        """Lock the feet of a batch's frames: -> rotations (n, J, 4), per foot how far the lock missed (n,), how far
        the root came down (n,; `root_out` is lowered in place), and the drop carried into each step (S,).
        `clamp` is the batch's footprint_offsets (the body already carried on by them); `drop_before_closing` the drop of
        the frame before the batch's closing frame, if that is its only frame; `w_down` the landing's lock weight as it
        would fade in by heel strike (`w_on` is in by touchdown), by which a swing foot lets go of its lift."""
        n = rows.n
        left, landed = clamp.left, clamp.landed
        # (rows: the steps' end poses too; None: no step of the batch is carried on)
        swing = self.swing_shift(rows, left, landed, feet) if clamp.any() else None
        # (a step carried on toward its footprints holds its rolling-off foot's pivot as it did: _pivot_pinned)
        retargeted = np.array([self._retargeted.get(f.index, 0.0) > 0.0 for f in batch.landings])[rows.sidx]
        targets, reach, landing_goal, pins = self._targets(batch, rows, feet, landings, state.foot_end, rot_out,
                                                           weight, w_off, w_on, roll_in, swing, retargeted)
        fk = legs_transforms(self.skeleton, self.legs, root_out, rot_out)
        landing = {foot: rows.swinging(foot) & (w_off < w_on) for foot in FEET}
        drop, carried = self._root_drop(batch, rows, self._reach_need(targets, reach, fk, n, landing), state.drop,
                                        fade_in, drop_before_closing)
        root_out[:, 1] -= drop
        down = drop[:, None] * np.array([0.0, 1.0, 0.0])
        fk = {foot: (grot, {j: p - down for j, p in gpos.items()}) for foot, (grot, gpos) in fk.items()}
        held = {}
        # (from TOE_OFF_NEAREST_S before toe-off on, more and more as in flight; from K0 over TOE_OFF_IN_S at least)
        lifted = np.maximum(rows.k1, rows.k0 + TOE_OFF_IN_S)[rows.sidx]
        toward_off = smoothstep((rows.local - lifted) / TOE_OFF_NEAREST_S + 1.0)
        for foot, leg in self.legs.items():  # the body came down for a held rolling-off foot as far as it may
            free = targets[foot].ankle - pins[foot]
            flying = rows.swinging(foot) & (rows.local > rows.k1[rows.sidx]) & ~retargeted
            toe_off = np.where(rows.swinging(foot), toward_off, 0.0)
            hip = fk[foot][1][leg.hip]
            held[foot] = self._within_reach(free, pins[foot], hip, leg, targets[foot].softness, rows.sidx,
                                            np.where(retargeted, 0.0, toe_off))
            targets[foot].ankle = free + held[foot]
            targets[foot].ankle += self._toe_off_lift(targets[foot].ankle - hip, fk[foot][1][leg.ankle] - hip, leg,
                                                      targets[foot].softness, toe_off * (1.0 - w_on))
            held[foot] = np.where(flying[:, None], held[foot], 0.0)  # (let go on its own time: _lift_swing_feet)
        moved = None if swing is None else swing[:n] - self.body_shift(rows, clamp, rows.sidx, rows.local)
        self._lift_swing_feet(batch, rows, targets, fk, rot_out, landing_goal, landings, raw_rot, w_down, roll_in, moved,
                              held)
        self._clear_of_standing_foot(rows, targets, fk)
        for foot, leg in self.legs.items():  # a target beyond the straight leg (the body came down all it may)
            targets[foot].softness = np.maximum(targets[foot].softness, self._overreach_softness(targets[foot], fk[foot], leg))
        rot_out, missing = lock_legs(self.skeleton, self.legs, root_out, rot_out, targets, fk)
        return rot_out, missing, drop, carried

    def footprint_offsets(self, batch, landing_across=None) -> FootprintOffsets:
        """Where a step's forward length was clamped to the library's domain (a sidestep, a step back, one in
        place), how far (S, 3; horizontal, world) the footprint it lands on lies along the step from where the
        clamped length puts it, and, where the step before was carried on so, how far the footprint it leaves lies
        from where its blend takes off (a step not clamped itself too: after a long stride); all of it from a clamp
        of CLAMP_RETARGET_M on, less below. Blended as a 0.3 m forward step and pulled back onto its footprints, a
        sidestep's body rocked 17 cm forward and back every step and its swing foot looped 17 cm ahead; the body and
        the swing foot now go on toward them (body_shift, swing_shift). Where the width was clamped, the body goes
        on across the step toward its footprints (body_left, body_landed), as it stays between the feet: with the
        blend's, the pelvis went over each standing foot, 25 cm from side to side where the footprints crossed the
        line by 10 cm, 33 cm where they lay 0.6 m apart (3.2 and 8.1 cm now, as between the library's narrowest and
        widest). Where they lie wider apart, the swing foot goes across too (it swung 25 cm inside its footprints'
        line); where narrower, it is left to the lock, and so is a landing turned too far: carried across, a
        crossing swing leg ran into the standing one. A library that does not vary the width (an import of straight
        walking) has every step's width so clamped, to its blend's own: `landing_across` (S,) is how far each landing
        footprint lies across from where the blend lands the foot, toward the swing foot's side (engine.walk's
        _landing_across); its pelvis went over each standing foot, 19 cm from side to side with footprints 0.25 m
        apart (4.2 cm now, as at any width). A walk's first step leaves from clear ground (_clear_start)."""
        left, landed = np.zeros((len(batch.plans), 3)), np.zeros((len(batch.plans), 3))
        body_landed = np.zeros((len(batch.plans), 3))  # across, in each stance frame: turned to the world's below
        for s, (plan, landing) in enumerate(zip(batch.plans, batch.landings)):
            if landing_across is None:
                wider = plan.requested.get("lateral_m", 0.0) - plan.params.get("lateral_m", plan.requested.get("lateral_m", 0.0))
                clamped = plan.clamped
            else:  # a library that does not vary the width: its steps' own
                wider, clamped = float(landing_across[s]), True
            if clamped:
                body_landed[s, 0] = wider if plan.foot == "left" else -wider
            self._wider[landing.index] = clamped and wider > 0.0
        body_landed = quat.mul_vec(quat.from_yaw(np.array([f.yaw for f in batch.stances])), body_landed)
        self._across.update((f.index, across) for f, across in zip(batch.landings, body_landed))
        # (the footprint left lies across from where this blend has it by as much as the step before's landing did)
        body_left = -np.array([self._across.get(f.index - 1, np.zeros(3)) if f.index >= 2 else np.zeros(3)
                               for f in batch.landings])
        wide_left = np.array([[self._wider.get(f.index - 1, False)] for f in batch.landings])
        wide_landed = np.array([[self._wider[f.index]] for f in batch.landings])
        for s, (plan, stance, landing) in enumerate(zip(batch.plans, batch.stances, batch.landings)):
            short = plan.requested.get("forward_m", 0.0) - plan.params.get("forward_m", plan.requested.get("forward_m", 0.0))
            share = float(smoothstep(abs(short) / CLAMP_RETARGET_M)) if plan.clamped else 0.0
            self._retargeted[landing.index] = share
            self._params[landing.index] = {**plan.requested, **plan.params}
            before = self._retargeted.get(landing.index - 1, 0.0) if landing.index >= 2 else 0.0
            if share == 0.0 and before == 0.0:
                continue
            turn = quat.from_yaw(np.array(stance.yaw))
            landed[s] = share * quat.mul_vec(turn, np.array([0.0, 0.0, short]))
            given = step_footprints(self._params[landing.index], plan.foot)
            if before > 0.0:
                # The step before was carried on toward its footprints, so this one leaves from farther than its blend
                # takes off. Where this one is carried on too (a walk of such steps), from where its clamped steady
                # state has the footprint left; as far as it is not, along the step from where its blend starts it
                # (its steady state carried over from the step before's): after a clamped long stride the body went
                # on at the blend's pace while the trailing foot stood 30 cm farther back, and came down 11-14 cm more
                # at up to 2.8-3.5 m/s (the landing knee at 820-1,170 deg/s).
                apart = self.footsteps[landing.index - 2].position - stance.position
                start = given[0][0]
                if batch.carry[s] > 0.0:
                    start = start + batch.carry[s] * (step_footprints(self._params[landing.index - 1], plan.foot)[0][0] - start)
                ahead = quat.mul_vec(turn, np.array([0.0, 0.0, 1.0]))
                along = np.dot(apart - quat.mul_vec(turn, start), ahead) * ahead
                left[s] = before * (share * (apart - quat.mul_vec(turn, given[0][0])) + (1.0 - share) * along)
            elif landing.index == 1 and short < 0.0:  # the walk's first, shorter than any: it comes from where a walk
                # of its steps as asked would (from farther back, a longer one's legs were overstretched)
                asked = step_footprints({**plan.params, **plan.requested}, plan.foot)
                left[s] = share * quat.mul_vec(turn, asked[0][0] - given[0][0])
        left[:, 1] = 0.0  # (the landing's offset is along the step already)
        for s, landing in enumerate(batch.landings):
            if landing.index == 1 and self.terrain is not None:
                left[s] += self._clear_start(batch.plans[s], batch.stances[s], left[s])
        return FootprintOffsets(left + wide_left * body_left, landed + wide_landed * body_landed,
                                left + body_left, landed + body_landed)

    def _clear_start(self, plan, stance, left) -> np.ndarray:
        """How far (3,) forward a walk's first step takes its trailing foot's start (it stands on no footprint: where
        its blend starts it, `left` on) for the ground under it to lie no higher than CLEAR_START_RISE_M above the
        first footprint: on toward it and a little past it (CLEAR_START_TRIES, CLEAR_START_AHEAD_M); not at all
        where it is clear already, or nowhere. In front of a 0.8 m wall the foot stood on top of it, the ankle 0.91 m
        up, and came down at 3,300-5,100 deg/s."""
        behind, behind_yaw = step_footprints({**plan.requested, **plan.params}, plan.foot)[0]
        turn = quat.from_yaw(np.array(stance.yaw))
        start = stance.position + quat.mul_vec(turn, behind) + left
        ahead = quat.mul_vec(turn, np.array([0.0, 0.0, 1.0]))
        sole = quat.mul_vec(quat.from_yaw(np.array(stance.yaw + behind_yaw)), np.array([0.0, 0.0, 1.0]))[[0, 2]]
        for way in np.linspace(0.0, max(-behind[2], 0.0) + CLEAR_START_AHEAD_M, CLEAR_START_TRIES):
            at = (start + way * ahead)[[0, 2]]
            ground = self.terrain.highest_between(at + CLEAR_START_SOLE_M[0] * sole, at + CLEAR_START_SOLE_M[1] * sole,
                                                  CLEAR_START_SOLE_M[2])
            if ground <= stance.position[1] + CLEAR_START_RISE_M:
                return way * ahead * [1.0, 0.0, 1.0]
        return np.zeros(3)

    @staticmethod
    def body_shift(rows: BatchRows, offsets: FootprintOffsets, step, time) -> np.ndarray:
        """The body's share (R, 3) at rows of steps `step` (R,) and times `time` (R,) on their clocks: from half
        the offset of the footprint left to half that of the one landed on over the step (it is between them)."""
        k0, k3 = rows.k0[step], rows.k3[step]
        along = np.clip((time - k0) / np.maximum(k3 - k0, 1e-6), 0.0, 1.0)[:, None]
        left, landed = offsets.body_left[step], offsets.body_landed[step]
        return 0.5 * (left + along * (landed - left))

    @staticmethod
    def swing_shift(rows: BatchRows, left, landed, feet) -> np.ndarray:
        """The swing foot's (rows, 3): from the offset of the footprint left to that of the one landed on, as far
        as its blend has gone from its step's first pose to its last (`feet`: each foot as blended and placed), so
        that the blend's own way forward is taken back."""
        step = rows.step
        ankle = np.where(rows.swing_left[step][:, None], feet["left"].ankle, feet["right"].ankle)
        a, b = ankle[rows.starts][step], ankle[rows.ends][step]
        way = (b - a) * [1.0, 0.0, 1.0]
        gone = np.clip(np.sum((ankle - a) * way, axis=-1) / np.maximum(np.sum(way * way, axis=-1), 1e-12), 0.0, 1.0)
        return left[step] + gone[:, None] * (landed[step] - left[step])

    def _targets(self, batch, rows: BatchRows, feet, landings, foot_end, rot_out, weight, w_off, w_on, roll_in, swing,
                 retargeted):
        """The lock's ankle targets per foot, how much each leg's reach brings the body down (n,), where
        each landing ankle stands at heel strike (n, 3), and the part of each target (n, 3) that holds a
        rolling-off foot's pivot (FootLocking._pivot_pinned), to be cut short where the leg cannot reach it.
        A swing foot's blended path goes on by `swing` (rows, 3; swing_shift; None: not at all) toward a
        clamped step's footprints; `retargeted` (n,) marks the frames of such steps."""
        n, sidx, starts, ends = rows.n, rows.sidx, rows.starts, rows.ends
        targets, reach, landing_goal, pins = {}, {}, {}, {}
        use_off = (w_off >= w_on)[:, None]
        for foot in FEET:
            swing_f = rows.swinging(foot)
            blended, landing = feet[foot], landings[foot]
            pos, frot, stand = blended.ankle, blended.rotation, blended.standing
            if swing is not None:
                pos = pos + np.where(rows.swings(foot)[rows.step][:, None], swing, 0.0)
            # Roll-off: this foot's own motion carried over from where it stood at the end of the step
            # before (continuity); the first step of a walk keeps the blended start.
            start_pos, start_rot = pos[starts].copy(), frot[starts].copy()
            start_pos[1:], start_rot[1:] = stand[ends[:-1]], frot[ends[:-1]]
            if foot in foot_end:
                start_pos[0], start_rot[0] = foot_end[foot]
            carry = quat.mul(start_rot, quat.inv(frot[starts]))
            off_pos = start_pos[sidx] + quat.mul_vec(carry[sidx], pos[:n] - pos[starts][sidx])
            off_rot = quat.mul(carry[sidx], frot[:n])
            # A free or rolling-off leg reaches softly (from K0 to K1 the softness grows in).
            soft = np.where(swing_f, SOFT_REACH_M * roll_in * (1.0 - w_on), 0.0)
            rolling = swing_f & (rows.local <= rows.k1[sidx])
            pin = self._pivot_pinned(foot, start_pos, start_rot, off_pos, off_rot, rot_out[:, self.legs[foot].toe], rolling,
                                     retargeted, rows)
            # Landing: move the blended landing onto the requested footprint (the interpolation error);
            # at heel strike the ankle stands where the foot rolls down from onto its footprint
            goal = np.array([f.position for f in batch.landings]) + landing.stand
            on_pos = goal[sidx] + quat.mul_vec(landing.turn[sidx], pos[:n] - pos[ends][sidx])
            # from touchdown on the heel stays where it lands: the blend's way on from there is made up just before
            down = rows.local >= landing.touchdown[sidx]
            ahead = smoothstep((rows.local - (landing.touchdown - TOUCHDOWN_IN_S)[sidx]) / TOUCHDOWN_IN_S)
            way = np.where(down[:, None], (landing.heel[:n] - landing.heel[ends][sidx]) * [1.0, 0.0, 1.0],
                           ahead[:, None] * landing.slide[sidx])
            on_pos = on_pos - quat.mul_vec(landing.turn[sidx], way)
            on_rot = quat.mul(landing.foot_turn[sidx], frot[:n])
            landing_goal[foot] = goal[sidx]
            rotation = np.where(swing_f[:, None], np.where(use_off, off_rot, on_rot), frot[:n])
            pins[foot] = np.where((swing_f & use_off[:, 0])[:, None], pin, 0.0)
            ankle = np.where(swing_f[:, None], np.where(use_off, off_pos + pin, on_pos), stand[:n])
            ankle = self._above_takeoff(foot, ankle, rotation, rot_out[:, self.legs[foot].toe],
                                        np.where(swing_f & use_off[:, 0], w_off, 0.0), batch, sidx)
            targets[foot] = FootTarget(ankle, rotation, weight[foot], softness=soft)
            # the root comes down for standing, landing and (as their lock fades) rolling-off legs: on a
            # steep climb the body would otherwise rise faster than the trailing foot can push off
            reach[foot] = np.where(swing_f, np.maximum(w_on, w_off), 1.0)
        return targets, reach, landing_goal, pins

    def _pivot_pinned(self, foot, start_pos, start_rot, off_pos, off_rot, toe_rot, rolling, retargeted, rows: BatchRows
                      ) -> np.ndarray:
        """Horizontal ankle offsets (n, 3) that keep a rolling-off foot's pivot still while it rolls off (`rolling`,
        n): its toe joint (the foot turns about it as the heel rises), from where it was at its step's start
        (start_pos, start_rot: (S, ...)), then its toe tip as the ball rises above it (toe_rot (n, 4): the toe's
        local rotation). The blend's own roll-off slides the foot: on a turn, as the foot yaws, the toe tip by 21 mm
        on the curve (median of the steps); a step carried over from one of another length moves it on by the
        difference (from a level onto tight stairs, 19 cm). It is held all the way, climbing too: held at most 4 cm
        there, the toe slid up to 6 cm on steep rough climbs.

        Then it is let go by TOE_OFF_RELEASE_SWING of the swing, on a cubic Hermite that leaves at the speed that
        would keep the pivot still on (the blend's motion into the next frame): the foot's own motion takes over
        from rest. (Let go as its tip rose 12 mm, the ankle's speed jumped in a frame by the way a carry-over moves
        it on: from a level onto tight stairs by 2.6 m/s, and the knee turned at 520 deg/s.) A step carried on
        toward its footprints (`retargeted`, n: footprint_offsets) is another step's blend, whose motion at toe-off
        is not its foot's: its pivot is held on until the tip has risen (TOE_OFF_HOLD_M, TOE_OFF_HOLD_S), and then
        as long as the lock holds the foot (let go over the swing so, a sidestep's ankle went 1 cm farther forward
        and a step backwards turned a foot at 685 deg/s, 614 before)."""
        leg = self.legs[foot]
        if not np.any(rolling):
            return np.zeros_like(off_pos)
        joint = off_pos + rotate_fixed(off_rot, self.skeleton.offsets[leg.toe])
        if leg.toe_tip is not None:  # the toe tip takes over as the ball rises 1 to 4 mm above it
            tip = joint + rotate_fixed(quat.mul(off_rot, toe_rot), leg.toe_tip)
            ball = off_pos + rotate_fixed(off_rot, leg.ball_local)
            on_tip = smoothstep((ball[:, 1] - tip[:, 1] - 0.001) / 0.003)[:, None]
        step = np.zeros_like(off_pos)
        step[1:] = joint[1:] - joint[:-1] if leg.toe_tip is None else \
            (1.0 - on_tip[1:]) * (joint[1:] - joint[:-1]) + on_tip[1:] * (tip[1:] - tip[:-1])
        # a step's first frame moves from where its foot stood at the step's start
        first = rows.bounds[:-1][(rows.bounds[:-1] < rows.bounds[1:]) & rolling[np.minimum(rows.bounds[:-1], rows.n - 1)]]
        step[first] = joint[first] - (start_pos + rotate_fixed(start_rot, self.skeleton.offsets[leg.toe]))[rows.sidx[first]]
        step[:, 1] = 0.0
        last = np.full(len(rows.bounds) - 1, -1)
        np.maximum.at(last, rows.sidx[rolling], np.flatnonzero(rolling))
        after = ~rolling & (last[rows.sidx] >= 0)  # (its step's rows after it)
        holding = rolling.astype(float)
        if leg.toe_tip is not None and np.any(retargeted):
            # less and less as the tip rises or time passes, and once let go for good (a foot stepping down goes below it)
            rise = tip[:, 1] - tip[np.maximum(last, 0), 1][rows.sidx]
            since = rows.local - rows.k1[rows.sidx]
            lifting = (1.0 - smoothstep(rise / TOE_OFF_HOLD_M)) * (1.0 - smoothstep(since / TOE_OFF_HOLD_S))
            holding = np.where(after & retargeted, lifting, holding)
            holding = np.minimum.accumulate(holding - 2.0 * rows.sidx) + 2.0 * rows.sidx  # (each step's own)
        moved = np.cumsum(step * holding[:, None], axis=0)
        before = np.concatenate([np.zeros((1, 3)), moved])[rows.bounds[:-1]]  # what earlier steps moved
        pin = before[rows.sidx] - moved
        released = np.flatnonzero(after & ~retargeted)
        if len(released):
            s = rows.sidx[released]
            at, nxt = np.maximum(last, 0), np.minimum(np.maximum(last, 0) + 1, rows.n - 1)
            rate = -step[nxt] / np.maximum(rows.local[nxt] - rows.local[at], 1e-6)[:, None]
            rate[(nxt >= rows.bounds[1:]) | (nxt == at)] = 0.0  # (no frame after it in its step)
            t0 = rows.local[at][s]
            span = np.maximum(rows.k1[s] + TOE_OFF_RELEASE_SWING * (rows.k3[s] - rows.k1[s]) - t0, 1e-6)
            u = np.clip((rows.local[released] - t0) / span, 0.0, 1.0)[:, None]
            pin[released] = ((2 * u - 3) * u * u + 1) * pin[at[s]] + ((u - 2) * u + 1) * u * span[:, None] * rate[s]
        return pin

    def _descent_excess(self, batch, rows: BatchRows, release: float) -> np.ndarray:
        """How far (n,) a swing foot flies too high where its step goes down from where it did not come down to:
        a step's blend takes off a step above its stance (its steady state: stance height less its rise), and
        carried over from the step before only so far, its foot flew on that path: stepping down off a 0.25 m
        box, 33 cm over the box top. The excess over the highest of the footprints left, stood on and landed on
        (times the carry-over) grows in over DESCENT_GROW of the swing after toe-off and is let go from
        `release` of it to the landing."""
        stance = np.array([f.position[1] for f in batch.stances])
        rise = np.array([p.params.get("rise_m", 0.0) for p in batch.plans])  # a library without it walks level
        left = np.array([self.footsteps[f.index - 2].position[1] if f.index >= 2 else np.nan for f in batch.landings])
        highest = np.fmax(np.fmax(left, stance), [f.position[1] for f in batch.landings])
        excess = np.nan_to_num(np.maximum(stance - rise - highest, 0.0)) * batch.carry
        k1, k3 = rows.k1[rows.sidx], rows.k3[rows.sidx]
        swing = np.maximum(k3 - k1, 1e-6)
        grow = smoothstep((rows.local - k1) / (DESCENT_GROW * swing))
        let_go = 1.0 - smoothstep((rows.local - k1 - release * swing) / ((1.0 - release) * swing))
        return excess[rows.sidx] * grow * let_go

    def _within_reach(self, ankle, offset, hip, leg: Leg, softness, sidx, nearest) -> np.ndarray:
        """`offset` (F, 3) cut short where it would take the ankle (F, 3) beyond where the leg reaches fully from
        the hip (F, 3; within `softness` (F,) of full extension a soft leg falls short), or, where the ankle is
        beyond it already, farther away: holding a trailing foot back on a stair up overstretched the leg by 3 mm.
        Once cut within a step (`sidx` (F,): each frame's), it stays so: let go as the hip came nearer, the
        offset came back at once and snapped the knee (1,040 deg/s). But where it is cut by a little (up to
        LIFT_OFF_CUT_M, less and less), the ankle goes instead to the reachable place nearest the held one (toward
        the hip: the foot lifts off its pivot rather than slide along the ground, and comes back as smoothly as
        the hip nears; its toe tip slid by up to 43 mm between steps of unlike lengths); cut by more (a step
        beyond the library's reach), it is let go along as before. By `nearest` (F,) it goes to that nearest place
        however far it is cut: in flight (a pivot let go over the swing, _pivot_pinned; cut there, the ankle jumped
        5 cm in a frame, a sharp turn at 120 fps, 926 deg/s) and more and more over the last TOE_OFF_NEAREST_S
        before toe-off (cut on its last frame on the ground and not in the next, the ankle went 2 cm aside and back,
        a long stride's turn at 60 fps)."""
        a = ankle - hip
        full = np.minimum(REACH_FRACTION, 1.0 - softness / self._leg_length(leg)) * self._leg_length(leg)
        reach = np.maximum(full, np.linalg.norm(a, axis=-1))
        pp, ap = np.sum(offset * offset, axis=-1), np.sum(a * offset, axis=-1)
        # the largest share t of the offset with |a + t offset| <= reach (a root of the quadratic in t)
        root = np.sqrt(np.maximum(ap**2 - pp * (np.sum(a * a, axis=-1) - reach**2), 0.0))
        share = np.where(pp > 1e-12, np.clip((root - ap) / np.maximum(pp, 1e-12), 0.0, 1.0), 1.0)
        # the least share so far in each step: shares in [0, 1], each step's lowered below all before it
        share = np.minimum.accumulate(share - 2.0 * sidx) + 2.0 * sidx
        cut = share[:, None] * offset
        held = a + offset
        closest = hip + held * np.minimum(1.0, reach / np.maximum(np.linalg.norm(held, axis=-1), 1e-12))[:, None] - ankle
        lift_off = 1.0 - smoothstep((1.0 - share) * np.sqrt(pp) / LIFT_OFF_CUT_M)
        lift_off = lift_off + nearest * (1.0 - lift_off)
        return cut + lift_off[:, None] * (closest - cut)

    def _toe_off_lift(self, ankle, blended, leg: Leg, softness, share) -> np.ndarray:
        """How far (F, 3) up a leg's ankle target goes (`ankle`: F, 3, from the hip) for the hip-to-ankle distance to
        come toward the blend's (`blended`: its ankle from the hip) by up to TOE_OFF_BEND_M, by `share` (F,): over the last
        TOE_OFF_NEAREST_S before toe-off, and on in flight. Held at its pivot as the body went on (a climb, a long
        step), the trailing leg stood straight until toe-off, its knee barely turning, then bent at 700-765 deg/s
        in a frame as the foot followed its blend up. Lifted, not moved toward the hip: so the toe leaves the ground
        rather than slide along it (moved toward the hip, long strides' toes slid up to 62 mm)."""
        full = np.minimum(REACH_FRACTION, 1.0 - softness / self._leg_length(leg)) * self._leg_length(leg)
        reach = full - share * np.clip(full - np.linalg.norm(blended, axis=-1), 0.0, TOE_OFF_BEND_M)
        # the height under the hip at which the ankle lies `reach` from it, where it lies across the ground
        depth = np.sqrt(np.maximum(reach**2 - ankle[:, 0] ** 2 - ankle[:, 2] ** 2, 0.0))
        up = np.clip(-ankle[:, 1] - depth, 0.0, TOE_OFF_LIFT_M)
        return up[:, None] * np.array([0.0, 1.0, 0.0])

    def _root_drop(self, batch, rows: BatchRows, need, drop_before: float, fade_in,
                   drop_before_closing: float) -> tuple[np.ndarray, np.ndarray]:
        """How far (n,) the root comes down, from what the legs' reach needs (n,), and the drop carried into each
        step (S,): smoothed segment by segment (see BatchRows), each from its own frames plus the drop carried in.
        The closing frame stays down as far as the frame before it, as the next step's first frame would."""
        bounds, sidx, frames = rows.bounds, rows.sidx, rows.frames
        S = len(batch.plans)
        half = max(int(round(0.08 * self.fps)), 1)
        # What a step's smoothing sees coming (it looks ahead; at least the need) grows in from its first frame
        # over what is needed at once: the step before, already out, could not see it. (Grown in as the larger of
        # the two, the body dropped 7 mm in a frame where they crossed, onto a straight knee: 1,034 deg/s.)
        need = np.maximum(need, 0.0)
        grown = smoothstep((frames - batch.firsts[sidx]) / half)
        smooth = need + grown * (smooth_lift_segments(need, rows.segments, half) - need)
        # The drop carried into each step: the previous step's last frame (a recurrence over steps).
        carry = np.empty(S)
        carry_in = drop_before
        last = np.maximum(bounds[1:] - 1, 0)
        last_smooth, last_fade = smooth[last].tolist(), fade_in[last].tolist()
        for step in range(S):
            carry[step] = carry_in
            if bounds[step + 1] > bounds[step]:
                carry_in = max(last_smooth[step], carry_in * last_fade[step])
        drop = np.maximum(smooth, carry[sidx] * fade_in)
        if rows.closing:  # (smoothed on its own, it saw nothing of the need that held the body down before it)
            drop[-1] = max(drop[-1], drop[-2] if rows.n > 1 else drop_before_closing)
        return drop, carry

    def _clear_of_standing_foot(self, rows: BatchRows, targets, fk) -> None:
        """Move each swing foot sideways (its target's lift) where its sole would pass within CLEAR_OF_FOOT_M of the
        standing foot's sole, or within CLEAR_OF_SHIN_M of its shin (each as a line: the sole from the heel to the
        tip of the straight toe, the shin from the ankle to the knee): to its own side of the standing foot, as the
        blends pass, smoothly, all of it while the foot flies free. Crossing over by 6 cm the soles passed 3.2 cm
        apart and the shins 7.2 cm, turning back in two footsteps 2.4 and 3.6 cm (bench/leg_clearance.py)."""
        half = max(int(round(0.06 * self.fps)), 1)
        for foot in FEET:
            other = other_foot(foot)
            leg, stance_leg, target = self.legs[foot], self.legs[other], targets[foot]
            free = np.where(rows.swinging(foot), 1.0 - np.clip(target.weight, 0.0, 1.0), 0.0)
            at = np.flatnonzero(free > 1e-3)
            if not len(at):
                continue
            ankle, rotation = self._aimed_foot(target, fk[foot], leg, at)
            ankle = ankle + target.lift[at]
            sole = ankle[:, None] + rotate_fixed(rotation, self._sole_line(leg))  # (m, 2, 3) heel, toe tip
            o_ankle, o_rotation = targets[other].ankle[at], targets[other].rotation[at]
            o_sole = o_ankle[:, None] + rotate_fixed(o_rotation, self._sole_line(stance_leg))
            # the swing sole against the standing sole and against the standing shin, in one batch (2, m, 3)
            a, b = segment_closest(sole[None, :, 0], sole[None, :, 1], np.stack([o_sole[:, 0], o_ankle]),
                                   np.stack([o_sole[:, 1], fk[other][1][stance_leg.knee][at]]))
            apart = a - b
            room = np.array([CLEAR_OF_FOOT_M, CLEAR_OF_SHIN_M])[:, None]
            short = np.sqrt(np.maximum(room**2 - apart[..., 1] ** 2, 0.0)) - np.hypot(apart[..., 0], apart[..., 2])
            need = np.zeros(rows.n)
            need[at] = np.maximum(short.max(axis=0), 0.0)
            if not np.any(need > 0.0):
                continue
            side = rotate_fixed(o_rotation, np.array([1.0 if foot == "left" else -1.0, 0.0, 0.0])) * [1.0, 0.0, 1.0]
            way = np.zeros((rows.n, 3))
            way[at] = quat.normalize(side)
            push = smooth_lift_segments(need, rows.segments, half) * smoothstep(free / 0.5)
            target.lift = target.lift + push[:, None] * way

    def _sole_line(self, leg: Leg) -> np.ndarray:
        """The sole as a line in the foot's frame (2, 3): the heel, the tip of the straight toe."""
        tip = self.skeleton.offsets[leg.toe] + (leg.toe_tip if leg.toe_tip is not None else 0.0)
        return np.stack([leg.heel_local, tip])

    def _lift_swing_feet(self, batch, rows: BatchRows, targets, fk, rot_out, landing_goal, landings, raw_rot, w_down, roll_in,
                         moved, held):
        """Set each target's lift: a swing foot kept above the terrain, or without one above the footprints'
        level; either way brought down where it flies too high (_descent_excess). Over a terrain it is let go
        sooner: held as long as over the floor, coming down the stairs' top step the foot met the nosing late
        and the knee straightened at 600 deg/s (504 with none). `moved` (n, 3) is how far a swing foot goes on toward
        the footprints asked for, beyond its body (footprint_offsets; None: nowhere): where the lock does not hold it.
        `w_down` (n,): the landing's lock weight as it would fade in by heel strike (engine.walk's _lock_fades)."""
        sidx, local, k1 = rows.sidx, rows.local, rows.k1[rows.sidx]

        def onward(foot):  # (the pivot is let go on its own time, not as the lock lets go of the foot)
            unheld = np.where(rows.swinging(foot), 1.0 - np.clip(targets[foot].weight, 0.0, 1.0), 0.0)[:, None]
            return unheld * ((0.0 if moved is None else moved) + held[foot])

        if self.terrain is None:
            lowered = self._descent_excess(batch, rows, DESCENT_RELEASE)
            for foot in FEET:
                swing_f = rows.swinging(foot)
                # the clearance grows in after toe-off and is let go by the time the landing is half in (the
                # smoothing then ends inside the step: no drop at heel strike)
                grown = np.maximum(smoothstep((local - k1) / CLEARANCE_IN_S),
                                   smoothstep(self._gone_since_toe_off(targets[foot].ankle, rows, swing_f & (local > k1))
                                              / CLEARANCE_IN_M))
                clear = np.where(swing_f, grown * (1.0 - smoothstep(2.0 * w_down)), 0.0)
                down = np.where(swing_f, lowered, 0.0)
                targets[foot].lift = self._over_footprints(targets[foot], fk[foot], rot_out, foot, swing_f, clear,
                                                           batch, rows, down) + onward(foot)
            return
        # the first step's foot stands on no footprint (where its blend starts it: on a slope down, in the
        # ground behind the first footprint), so it is lifted onto the terrain from the walk's first frame
        none_behind = np.array([f.index < 2 for f in batch.landings])[sidx]
        lowered = self._descent_excess(batch, rows, DESCENT_RELEASE_TERRAIN)
        rolled = rows.rolled_off[sidx]  # (toe-off, ROLL_OFF_MIN_S after K0 at the earliest)
        for foot in FEET:
            swing_f = rows.swinging(foot)
            # lift grows in while the foot rolls off (K0..rolled) and is allowed until it lands
            free = np.where(swing_f, np.where(none_behind, 1.0, roll_in) * (1.0 - w_down), 0.0)
            after_toe_off = swing_f & (local > k1)
            rolling = swing_f & (local <= k1) & ~none_behind
            advance = self._edge_offsets(targets[foot], fk[foot], rot_out, foot, after_toe_off, rolling, local,
                                         rows.k0[sidx], k1, rolled, rows.k3[sidx], landing_goal[foot], rows.segment)
            advance[:, 1] -= np.where(swing_f, lowered, 0.0)  # (the lift then keeps it over the terrain)
            advance += onward(foot)
            landed = (landing_goal[foot], landings[foot].rotation[sidx], raw_rot[rows.ends, self.legs[foot].toe][sidx])
            lift = self._swing_lift(targets[foot], fk[foot], rot_out, foot, free, np.where(after_toe_off, free, 0.0),
                                    advance, rows, (local < rolled) & ~none_behind, landed,
                                    smoothstep(w_down / LANDED_DEPTH_FROM))
            targets[foot].lift = np.where(swing_f, lift, 0.0)[:, None] * np.array([0.0, 1.0, 0.0]) + advance

    @staticmethod
    def _gone_since_toe_off(ankle: np.ndarray, rows: BatchRows, flying: np.ndarray) -> np.ndarray:
        """How far (n,) each `flying` ankle (n, 3) has gone across the ground since its segment's first frame in
        flight (0 elsewhere): a step's flight is one run of frames in its segment."""
        gone = np.zeros(len(flying))
        at = np.flatnonzero(flying)
        if len(at):
            segment = rows.segment[at]
            starts = np.r_[True, segment[1:] != segment[:-1]]
            first = at[starts][np.cumsum(starts) - 1]
            way = ankle[at][:, [0, 2]] - ankle[first][:, [0, 2]]
            gone[at] = np.sqrt(np.einsum("ij,ij->i", way, way))
        return gone

    def _above_takeoff(self, foot, ankle, rotation, toe_rotation, weight, batch, sidx) -> np.ndarray:
        """Ankle targets (F, 3) of a rolling-off foot raised where its heel, ball or toe tip would go below the
        footprint it pushes off from (blends sink it by a millimetre or so before toe-off); `weight` (F,)
        fades the floor out after toe-off. The first step's foot has no footprint behind it: left as is."""
        behind = np.array([f.index - 2 for f in batch.landings])[sidx]
        rows = np.flatnonzero((weight > 0.0) & (behind >= 0))
        if not len(rows):
            return ankle
        seen = sorted(set(behind[rows].tolist()))  # the few footprints pushed off from
        where = np.searchsorted(seen, behind[rows])
        floor = np.array([self.footsteps[i].position for i in seen])[where]
        slope = np.array([self.footsteps[i].slope for i in seen])[where]
        sole = sole_points(self.legs[foot], self.skeleton, rotation[rows], toe_rotation[rows])
        if np.any(slope != 0.0):  # the footprint's plane under each contact point
            pts = ankle[rows, None, :] + sole
            under = floor[:, None, 1] + slope[:, None, 0] * (pts[..., 0] - floor[:, None, 0]) + slope[:, None, 1] * (pts[..., 2] - floor[:, None, 2])
            below = (under - pts[..., 1]).max(axis=-1)
        else:
            below = floor[:, 1] - (ankle[rows, 1] + sole[..., 1].min(axis=-1))
        ankle = ankle.copy()
        ankle[rows, 1] += weight[rows] * np.maximum(below, 0.0)
        return ankle

    def _over_footprints(self, target: FootTarget, fk, rot, foot, flying, clear, batch, rows: BatchRows, down) -> np.ndarray:
        """Without a terrain: an ankle lift (F, 3) that keeps a foot leaving its footprint (`flying`: its step's
        swing foot) above the lowest of the footprints its step goes from, over and to (and of where it started:
        the first frame of its segment, see BatchRows), and in flight above the one it left, then the one it
        lands on, where higher. The lock lets
        go of it after toe-off, and the body coming down for the other leg's reach took it down too, into the
        ground; a first step up, carried over from its level twin, sank its rolling-off foot toward where the
        rising step's own take-off is. The floor holds through the
        flight too, where neither lock holds: a step far beyond the library's (the body far down) took the free
        foot 8 cm into the floor there. In the flight (`clear`, F: 0 to 1) the sole keeps SWING_CLEARANCE_M over
        the floor, smoothly: on the curve and the zigzag the toe tip slid along it for 26-40 cm at no height.
        The foot is first brought `down` (F,), the floor holding under it."""
        lift = np.zeros((len(flying), 3))
        at = np.flatnonzero(flying)
        if not len(at):
            return lift
        leg = self.legs[foot]
        starts = rows.segments[:-1]
        both = np.concatenate([starts, at])
        pos, r = self._aimed_foot(target, fk, leg, both)
        pos[:, 1] -= down[both]
        lowest = pos[:, 1] + sole_points(leg, self.skeleton, r, rot[both, leg.toe])[..., 1].min(axis=-1)
        # the lowest of the footprints left, stood on and landed on, or where the foot started (the first step's
        # comes from no footprint) ...
        levels = np.array([[self.footsteps[max(f.index - 2, 0)].position[1], s.position[1], f.position[1]]
                           for s, f in zip(batch.stances, batch.landings)])
        start_low = lowest[:len(starts)][rows.segment[at]]
        floor = np.minimum(levels.min(axis=1)[rows.sidx[starts]][rows.segment[at]], start_low)
        # and in flight the footprint left, then the one landed on (from 0.3 to 0.7 of the swing), where higher:
        # a foot leaving a footprint 2 cm above the one it stood beside skimmed its level for 18 cm
        sid = rows.sidx[at]
        u = (rows.local[at] - rows.k1[sid]) / np.maximum(rows.k3[sid] - rows.k1[sid], 1e-6)
        way = levels[sid, 0] + (levels[sid, 2] - levels[sid, 0]) * smoothstep((u - 0.3) / 0.4)
        floor = np.maximum(floor, np.minimum(way, start_low))
        below = floor - lowest[len(starts):]
        required = np.zeros(len(flying))
        required[at] = np.maximum(below + SWING_CLEARANCE_M * clear[at], 0.0) * (clear[at] > 0.0)
        half = max(int(round(0.04 * self.fps)), 1)
        lift[at, 1] = np.maximum(np.maximum(below, 0.0), smooth_lift_segments(required, rows.segments, half)[at])
        lift[:, 1] -= down
        return lift

    def _reach_need(self, targets, reach_weight, fk, n: int, landing) -> np.ndarray:
        """How far (F,) the root must come down so every standing or landing ankle target is within reach
        (at most REACH_FRACTION of the straight leg). `fk`: the legs' chain transforms. A landing leg (frames
        `landing[foot]`) reaches no further than in the blend: where its footprint is lower or farther than the
        blend landed (a stair down), the body comes down the difference instead of the knee snapping straight."""
        need = np.zeros(n)
        for foot, w in reach_weight.items():
            leg, target = self.legs[foot], targets[foot]
            gpos = fk[foot][1]
            hip, ankle = gpos[leg.hip], gpos[leg.ankle]
            goal = ankle + target.weight[:, None] * (target.ankle - ankle)
            reach = REACH_FRACTION * self._leg_length(leg)
            if foot in landing:
                reach = np.where(landing[foot], np.minimum(reach, np.linalg.norm(ankle - hip, axis=-1)), reach)
            d = goal - hip
            allowed_y = goal[:, 1] + np.sqrt(np.maximum(reach**2 - d[:, 0] ** 2 - d[:, 2] ** 2, 0.0))
            need = np.maximum(need, np.where(w > 0.0, w * (hip[:, 1] - allowed_y), 0.0))
        # A target farther than the leg reaches from any height (a step far beyond the library's) would pull the
        # body to the floor: it comes down so far at most, and the leg is stretched toward the rest (reported).
        return np.minimum(need, MAX_DROP_OF_LEG * min(self._leg_length(leg) for leg in self.legs.values()))

    def _overreach_softness(self, target: FootTarget, fk, leg: Leg) -> np.ndarray:
        """Soft reach (F,) where the ankle target lies beyond the straight leg, so the leg comes straight
        without its knee snapping; none where the target is within reach (every walk within the library's)."""
        ankle = fk[1][leg.ankle]
        goal = ankle + target.weight[:, None] * (target.ankle - ankle)
        excess = np.linalg.norm(goal - fk[1][leg.hip], axis=-1) - REACH_FRACTION * self._leg_length(leg)
        return SOFT_REACH_M * smoothstep(excess / SOFT_REACH_M)

    def _leg_length(self, leg: Leg) -> float:
        """Hip to ankle of the straight leg."""
        return float(np.linalg.norm(self.skeleton.offsets[leg.knee]) + np.linalg.norm(self.skeleton.offsets[leg.ankle]))

    def _edge_offsets(self, target: FootTarget, fk, rot, foot, flying, rolling, local, k0, k1, rolled, k3, goal,
                      segment) -> np.ndarray:
        """Horizontal offsets (F, 3) that keep a swing foot out of a step's edge its blended path would take it
        through (the riser ahead of a foot leaving a stair, the nosing behind a foot coming down past it).
        Over the first APPROACH_S after toe-off the foot's way forward from where it took off is held back,
        and over the last APPROACH_S before heel strike it comes early toward its landing `goal` (F, 3), each
        by the least of APPROACH_SHARES that clears the terrain (failing all, the one that goes least deep),
        chosen per end and segment (`segment` (F,): each frame's, see BatchRows). The foot rises before it moves on,
        and comes over the edge before it drops. A foot whose toes stood in the riser ahead (a footprint in the
        middle of a short tread) draws back out of it (_back_out) as its heel rises (`rolling` (F,): from K0 to
        toe-off; all of the way by `rolled` (F,): BatchRows.rolled_off), then goes on as from there: lifted out of it
        at toe-off, the foot rose a riser's height in four frames and the knee snapped at 900-1,100 deg/s."""
        out = np.zeros((len(local), 3))
        leave = np.where(flying, 1.0 - smoothstep((local - k1) / APPROACH_S), 0.0)
        arrive = np.where(flying, smoothstep((local - (k3 - APPROACH_S)) / APPROACH_S), 0.0)
        leg = self.legs[foot]
        into = smoothstep((local - k0) / np.maximum(rolled - k0, 1e-6))  # (the draw-back comes in as the heel rises)
        for ramp, leaving in ((leave, True), (arrive, False)):
            rows = np.flatnonzero(ramp > 0.0)
            if not len(rows):
                continue
            pos, aimed = self._aimed_foot(target, fk, leg, rows)
            steps, first, where = np.unique(segment[rows], return_index=True, return_inverse=True)
            sole = sole_points(leg, self.skeleton, aimed, rot[rows, leg.toe])
            back = np.zeros((len(rows), 3))
            if leaving:
                drawn_back = self._back_out(leg, pos[first], sole[first], aimed[first])
                back = drawn_back[where] * (ramp * into)[rows, None]
                drawn = rolling & np.isin(segment, steps)  # the roll-off before, drawing back as the heel rises
                out[drawn] += drawn_back[np.searchsorted(steps, segment[drawn])] * into[drawn, None]
                pos = pos + back
            # toward where the foot took off (its first flying frame) or where it lands
            rest = (pos[first][where] if leaving else goal[rows]) - pos
            rest[:, 1] = 0.0
            shares = np.asarray(APPROACH_SHARES)[:, None, None] * ramp[rows, None]  # (C, R, 1)
            pts = (pos + shares * rest)[:, :, None, :] + sole  # (C, R, P, 3)
            depth = np.max(self.terrain.height_at(pts) - pts[..., 1], axis=-1)  # (C, R)
            worst = np.full((len(APPROACH_SHARES), len(steps)), -np.inf)
            for c in range(len(APPROACH_SHARES)):
                np.maximum.at(worst[c], where, depth[c])
            # the least share that clears (within a millimetre of the best, where none does: a rim under the sole)
            good = worst <= np.maximum(worst.min(axis=0), 0.0) + 0.001
            choice = np.argmax(good, axis=0)
            out[rows] += shares[choice[where], np.arange(len(rows))] * rest + back
        return out

    def _back_out(self, leg: Leg, ankle, sole, rotation) -> np.ndarray:
        """How far back (S, 3) feet at toe-off (ankles (S, 3), sole points (S, P, 3) from them, rotations (S, 4))
        draw back, along their heading, to take their toes out of a riser: the least of BACK_OUT_M that leaves
        them at most BACK_OUT_SLACK_M deeper in the terrain than the one that goes least deep. On 0.20-0.24 m
        treads the toes reach 10-11 cm into the next riser."""
        heading = quat.normalize(rotate_fixed(rotation, self.skeleton.offsets[leg.toe]) * [1.0, 0.0, 1.0])
        back = -np.asarray(BACK_OUT_M)[:, None, None] * heading  # (B, S, 3)
        pts = (ankle + back)[:, :, None, :] + sole
        depth = np.max(self.terrain.height_at(pts) - pts[..., 1], axis=-1)  # (B, S)
        good = depth <= np.maximum(depth.min(axis=0), 0.0) + BACK_OUT_SLACK_M
        return back[np.argmax(good, axis=0), np.arange(len(ankle))]

    @staticmethod
    def _aimed_foot(target: FootTarget, fk, leg, rows=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """Where the locking aims a foot at frames `rows`: its ankle and rotation moved toward the target by
        the target's weight, from the leg's chain transforms `fk`."""
        ankle, frot = fk[1][leg.ankle][rows], fk[0][leg.ankle][rows]
        w = target.weight[rows]
        return ankle + w[:, None] * (target.ankle[rows] - ankle), quat.slerp(frot, target.rotation[rows], w)

    def _swing_lift(self, target: FootTarget, fk, rot, foot, free, clear, advance, rows: BatchRows, rolling_off, landed,
                    landing) -> np.ndarray:
        """Smooth ankle lift (F,) that keeps the swing foot's contact points above the terrain: `free` (F,)
        in [0, 1] allows it (0 once the foot has landed), `clear` scales the clearance kept; `advance` (F, 3)
        moves the ankle first. The depth a foot stands in on its own footprint (a toe tip in the next stair's
        riser) is the footprint's, not the swing's: the depth at its step's first frame is left while it rolls off
        (`rolling_off`, F), and the depth of its `landed` pose (ankle,
        rotation and toe rotation, each (F, ...)) as it comes in (by the `landing` weight, F: all of it soon after
        the landing begins, so the lift has let go before the last frames). Lifting the foot out of them snapped
        the knee in a frame as the heel came up or the foot came down."""
        leg = self.legs[foot]
        pos, r = self._aimed_foot(target, fk, leg)
        need = self._terrain_depth(leg, pos + advance, r, rot[:, leg.toe], clear)
        standing_in = np.maximum(need[rows.segments[rows.segment]], 0.0)
        landed_in = np.maximum(self._terrain_depth(leg, *landed, np.zeros(len(need))), 0.0)
        need = need - rolling_off * standing_in - landing * landed_in
        required = np.where(free > 1e-3, np.maximum(need, 0.0), 0.0)
        half = max(int(round(0.04 * self.fps)), 1)
        lift = smooth_lift_segments(required, rows.segments, half)
        # As the landing comes in, the lock raises the foot toward a footprint above the blend's landing, and its need
        # of a lift falls as fast; smoothed as a lift, the lift lagged it by its window (35_01 onto the platform and the
        # stairs: 4.5-8.6 cm over its landing, then down at 1.8-3.6 m/s). Smoothed as a height to clear it comes down
        # with it (taken throughout, climbs of 0.20-0.24 m treads turned at 546-577 deg/s, 505-510 as a lift).
        over = smooth_lift_segments(required, rows.segments, half, (pos + advance)[:, 1])
        lift = lift - landing * np.maximum(lift - over, 0.0)
        # Over an obstacle near either footprint (a wall, a kerb, a trench's rim) the lift comes down over all the
        # time left to the landing (not cut short by the landing's fade), and rises from the step's first frame where
        # it is due too soon to rise to at LIFT_RISE_M_S: over a 30 cm wall 5 cm past the toes the knee turned at
        # 1,128 deg/s, over one 5 cm behind the landing heel at 1,188 (now 749 and 800; bench/obstacles.py).
        allowed = free > 1e-3
        down = spread_descent_segments(lift, required > 0.0, allowed, rows.segments)
        lift = np.maximum(lift * smoothstep(free / 0.15), down)
        rise = LIFT_RISE_M_S / self.fps
        lift = np.maximum(rise_limited_segments(lift, rows.segments, rise), spread_ascent_segments(lift, rows.segments, rise))
        return np.where(allowed, lift, 0.0)

    def _terrain_depth(self, leg: Leg, ankle, rotation, toe_rotation, clear) -> np.ndarray:
        """How far (F,) the foot's lowest contact point (sole_points) is below the terrain plus `clear` (F,) of
        SWING_CLEARANCE_M, for ankles (F, 3), foot rotations and toe rotations (F, 4)."""
        pts = ankle[:, None] + sole_points(leg, self.skeleton, rotation, toe_rotation)
        return np.max(self.terrain.height_at(pts) + SWING_CLEARANCE_M * clear[:, None] - pts[..., 1], axis=1)
