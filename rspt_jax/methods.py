"""The tracker methods, by name: each one declares what its policy reads (``TrainConfig.method``).

A :class:`MethodSpec` says which observations the tracker network reads (Vis_t, the grid map,
the predicted trajectory, a policy image of some kind), and from that which noise of evaluation
reaches it. Everything that depends on the method reads its entry here: the run config
(:class:`rspt_jax.rl.config.TrainConfig`'s ``use_vis`` / ``use_map`` / ``use_pred`` / ``image``
and ``validate``), the training program (what is observed and learnt), evaluation (which noise
switches change a trained policy), the paper's experiments (one trained run per method) and
``train.py --help`` (the list of methods). Adding a method is one :func:`register` call (README,
"Extending").

The paper's rows: each registration below quotes the sentence of the paper (its LaTeX source,
Experiments) that defines the method, says what it reads and where and how its run trains
(``rspt_jax.evaluate.experiments.RUNS``: in ``flexible_room``, the paper's FlexibleRoom+, against
the adversarial target, unless said), and where the code reads the paper otherwise ("Differs from
the paper", flagged and not changed, or "Reading", where the paper leaves it open). The RSPT
variants (RSPT(KF), RSPT trained under the DiMP-like detector, RSPT with GT) are runs of ``rspt``
with other flags, described under it; AD-VAT+ is a run of ``advat``.

Maps: a method that reads ``map`` reads the map *reconstructed* from depth
(``rspt_jax.perception.gridmap``) under its run's saved ``GridMapConfig``, whose ``exclusion``
rule (``"hold"``, the default, or ``"drop"``) says what the target's box pixels do; a ``gt_map``
method (TS's teacher) reads the *grounded* map (``rspt_jax.sensing.sensing.grounded_map``: the
exact layout, every cell known, the target not drawn), which no exclusion rule touches.

This module imports nothing of the package: every layer may read it.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """What one tracker method reads.

    Attributes:
      name: the ``--method`` value.
      label: the paper's name of the method (tables, ``--help``).
      vis: reads Vis_t (the localised target's position; the pose estimate's frame).
      map: reads the tracker-centric grid map (E'_map).
      pred: reads the predicted trajectory (E'_traj; the predictor is trained for it).
      image: the kind of policy image it reads (``TrackerObs.image``, one of
        ``rspt_jax.sensing.sensing.IMAGE_KINDS``), "" for none.
      image_depth: that image has a depth channel (depth noise reaches it; every kind of
        ``IMAGE_KINDS`` has one, "seg" too: [class, depth]).
      image_frames: the image stacks the last ``TrainConfig.image_frames`` frames (else one frame).
      box: reads the video tracker's box in image space (``TrackerObs.box``: centre, size, found).
      gt_map: the map it reads is the grounded one (the exact occupancy of the layout around the
        true tracker pose, every cell observed: ``rspt_jax.sensing.sensing.grounded_map``), not the
        one reconstructed from depth (needs ``map``).
      teacher: the method whose trained run this one imitates (``train.py --teacher-from RUN``;
        trained by distillation, ``rspt_jax.rl.distill``, not by RL); "" = trained by PPO. The
        teacher method must read only Vis_t and the map (no image, prediction or box).
    """

    name: str
    label: str
    vis: bool = True
    map: bool = False
    pred: bool = False
    image: str = ""
    image_depth: bool = False
    image_frames: bool = False
    box: bool = False
    gt_map: bool = False
    teacher: str = ""

    def noise_reaches(self, gt_target: bool, predictor_reads_map: bool) -> dict[str, bool]:
        """Which evaluation noise reaches a policy of this method. Depth noise: through localisation
        (unless ``gt_target``), the reconstructed map (not the grounded one, ``gt_map``), a predictor
        that reads the map, and a policy image with a depth channel; pose noise: through Vis_t's last
        position, the history and the reconstructed map's frames (not an image-only policy)."""
        recon_map = self.map and not self.gt_map
        depth = (self.vis and not gt_target) or recon_map or (self.pred and predictor_reads_map) or self.image_depth
        return {"depth": bool(depth), "pose": bool(self.vis or recon_map or self.pred)}


#: the registered methods, by name, in the order ``--help`` and the experiments list them
METHODS: dict[str, MethodSpec] = {}


def register(spec: MethodSpec) -> MethodSpec:
    """Adds (or replaces) the method ``spec.name``; returns ``spec``."""
    if spec.image_frames and not spec.image:
        raise ValueError(f"method {spec.name!r}: image_frames needs an image kind")
    if not (spec.vis or spec.map or spec.pred or spec.image or spec.box):
        raise ValueError(f"method {spec.name!r} reads nothing")
    if spec.gt_map and not spec.map:
        raise ValueError(f"method {spec.name!r}: gt_map needs map")
    if spec.teacher:
        teacher = METHODS.get(spec.teacher)
        if teacher is None or teacher.teacher:
            raise ValueError(f"method {spec.name!r}: its teacher {spec.teacher!r} must be a registered method "
                             "trained by RL")
        if teacher.image or teacher.pred or teacher.box:
            raise ValueError(f"method {spec.name!r}: its teacher {spec.teacher!r} may read only Vis_t and the map")
    METHODS[spec.name] = spec
    return spec


def get(name: str) -> MethodSpec:
    """The method ``name``; ValueError naming the registered ones otherwise."""
    if name not in METHODS:
        raise ValueError(f"--method must be one of {tuple(METHODS)}, got {name!r}")
    return METHODS[name]


def method_help() -> str:
    """The ``--method`` help text: every registered method with what it reads."""

    def reads(m: MethodSpec) -> str:
        parts = [p for p, on in (("Vis_t", m.vis), ("grounded map" if m.gt_map else "map", m.map),
                                 ("prediction", m.pred), ("image-space box", m.box)) if on]
        if m.image:
            parts.append(f"{m.image} image" + (" (frame stack)" if m.image_frames else ""))
        return " + ".join(parts) + (f", imitating a {m.teacher} run (--teacher-from)" if m.teacher else "")

    return "tracker method: " + "; ".join(f"{m.name} ({m.label}: {reads(m)})" for m in METHODS.values()) + "."


# ----------------------------------------------------------------------------- the paper's rows
# Table 2 (ablations): "We design some ablation versions of RSPT, namely VisT (Visibility of Target),
# VisT+RS (Reconstruct Structure), VisT+PT (Predict Trajectory), and RSPT (KF)." and "VisT serves as
# the foundational component of the state representation, with additional RS, PT, and KF modules
# added to create three other methods."

# VisT: Vis_t^1 = [P^{0,1}_t, P^1_last, C_inv] alone ("we define the visibility state of the target").
register(MethodSpec("vist", "VisT"))
# VisT+RS: Vis_t + E'_map(M0_t), the map reconstructed from depth ("RS enables the tracker to plan an
# optimal tracking route around obstacles by leveraging structural information"). Agrees.
register(MethodSpec("vist_rs", "VisT+RS", map=True))
# VisT+PT: Vis_t + E'_traj(tau_t), the MDN-RNN's prediction ("PT enables the tracker to adjust its
# trajectory in anticipation of the target's predicted motion"). The predictor is the paper's PT,
# TP(E_map(M0_t), E_traj(history)): it reads the reconstructed map (the map is built for it), the
# controller does not. Agrees.
register(MethodSpec("vist_pt", "VisT+PT", pred=True))
# RSPT: Phi_t = [Vis_t^1, E'_map(M0_t), E'_traj(tau_t)] ("Then, we construct a structure-aware motion
# representation that comprises the visibility state of the target, the tracker-centric local map,
# and the predicted trajectory"), trained by PPO against the adversarial target in flexible_room.
# Its runs (rspt_jax.evaluate.experiments.RUNS):
#
# * rspt (Tables 1-4): trained with the perfect detector. Reading: the paper's RSPT localises with
#   DiMP ("To improve cross-domain generalization, we adopt DiMP ..."), and it does not say that
#   training used another detector; cluttered_v2 evaluates under the DiMP-like detector, so this run
#   meets at evaluation a detector it did not train with.
# * rspt_dimp (Table 1, "RSPT (trained with the DiMP-like detector)"): no row of the paper; RSPT
#   trained under the detector noise cluttered_v2 evaluates with (protocols.CLUTTERED_DETECTOR),
#   the closer reading of the sentence above. Its figure bar stands beside the paper's RSPT.
# * rspt_kf (Table 2, RSPT(KF)): "Specially, in RS + KF, we replaces PT module in VisT + PT with an
#   off-the-shelf Kalman Filter as our trajectory prediction module. This linear KF filter is used to
#   forecast the future state of a dynamic process using a collection of (low-dimensional)
#   observations." Here: RSPT with --predictor.kind kf (Vis_t + map + the constant-velocity KF's
#   prediction; the KF reads the target's history only, not the map). Reading: the sentence says
#   "VisT + PT" with the PT replaced (no map), but names the method "RS + KF" and the table "RSPT
#   (KF)", which keep the map; the code follows the names (the map is read).
# * rspt_gt (Table 3, RSPT with GT): "Additionally, we constructed RSPT with GT by replacing the
#   estimated poses in RSPT (which are based on video tracker and depth image) with ground truth
#   poses. This method serves to verify the upper-bound of the structure-aware motion
#   representation-based approach without being impacted by the accuracy of the video tracker."
#   Here: --gt-target --gt-occlusion, trained and evaluated with Vis_t of the true target position
#   while at least one target pixel is in view (hidden behind an obstacle: not found, as a perfect
#   video tracker would miss it); the map is still reconstructed from depth and the tracker's own
#   pose is the simulator's (as in every clean row). Reading: the paper does not say whether the GT
#   run was also trained with GT (here it is), nor whether GT sees through obstacles (here it
#   does not: "the accuracy of the video tracker" is what is removed, not occlusion).
register(MethodSpec("rspt", "RSPT", map=True, pred=True))

# Table 1 (two-stage methods): "For perception, we use an off-the-shelf video tracker (VT) or a
# semantic segmentation model (Seg) to encode the raw-pixel observation into a state representation,
# e.g., the bounding box of target or the pixel-level segmentation mask." ... "The RL-based method
# is trained via deep reinforcement learning to handle high-dimensional state representation."

# VT+RL: the video tracker's state representation, "the bounding box of target" (the box of the
# current frame, in image space), to an RL controller; VisT is the 3-D visibility state instead (the
# paper reports them apart)
register(MethodSpec("vt_rl", "VT+RL", vis=False, box=True))
# Seg+VT+RL: the sentences above, and "We also notice that VT + RL and Seg + VT + RL achieve a
# comparable results, showing that additional semantic information about the scene is useless to
# the tracker." (a commented-out sentence of the source: "Seg + RL is Segmentation with Depth
# baseline which is based on [Hong et al. 2018] and takes segmentation mask from MMSegmentation and
# depth as reinforcement learning based controller's inputs."). Here: one frame of the semantic
# class image (none / floor / wall / obstacle / target) with depth, and Vis_t of the video tracker.
# Differs from the paper: (1) the VT part is Vis_t (the 3-D visibility state), while VT+RL reads the
# image-space box and the paper's sentence makes Seg+VT+RL VT+RL plus segmentation ("additional
# semantic information"): the two rows differ in more than the segmentation here; (2) the
# segmentation is the simulator's ground truth (hit ids), not the paper's UNet + FCN from
# MMSegmentation, so this Seg makes no errors. Flagged, not changed (its run trains as registered).
register(MethodSpec("seg_vt", "Seg+VT+RL", image="seg", image_depth=True))

# Table 1 (end-to-end methods): "Note that all the end-to-end methods (AD-VAT, AD-VAT+, and TS) use
# the RGB-D image as the input."
#
# AD-VAT: "It is worthy to notice that the AD-VAT tracker was trained in the FlexibleRoom without
# any obstacles." Here: a CNN-LSTM over the last TrainConfig.image_frames (4) RGB-D frames (the
# colour of the episode's look, depth), no Vis_t, trained against the adversarial target in
# scenes/families/curriculum/flexible_room_empty.toml (the training room, its randomised
# appearance, no obstacles: run ``advat``). Agrees; simplification: the LSTM runs over a window of
# 4 frames, not a recurrent state over the episode (AD-VAT's ConvLSTM). Under a recipe whose
# scripted target hides (``mixed``), that target has nothing to hide behind in the empty room and
# walks to uniform goals there (``TrackingEnv._hide_goal``).
# AD-VAT+ (run ``advat_plus``): "Differently, AD-VAT+ is an extension of AD-VAT and aims to handle
# more complex environments with obstacles via a two-stage learning strategy." Here: train.py
# --init-from the AD-VAT run (its tracker, target and predictor; fresh optimisers), trained on in
# flexible_room (obstacles). Agrees. Note: each stage gets the experiment's --total-env-steps, so
# AD-VAT+ has twice the env steps of a one-stage row (the paper gives no budgets).
register(MethodSpec("advat", "AD-VAT", vis=False, image="rgbd", image_depth=True, image_frames=True))
# the same CNN-LSTM on grounded images (depth + the true target mask), not a paper row
register(MethodSpec("e2e", "end-to-end on depth + target mask", vis=False, image="depth_target", image_depth=True,
                    image_frames=True))

# Table 3 (grounded states): "To identify the bottleneck for AOT, we devised two state
# representations utilizing different grounded states: semantic segmentation masks and depth
# images."
#
# Object Mask: "The first representation, Object Mask, employs instance-level object segmentation
# masks and depth images as inputs." Here: one frame of depth + the semantic class of the object
# each pixel hits (rspt_jax.sim.appearance.CLASSES: floor, wall, car, tree, ..., shared between
# families; the target its own label), no Vis_t. Differs from the paper: the labels are per class,
# not per instance (two cars carry one code). Flagged, not changed.
register(MethodSpec("object_mask", "Object Mask", vis=False, image="object_mask", image_depth=True))
# Target Mask: "The second representation, Target Mask, makes use of binary masks of the target and
# background, as well as depth images as inputs." Here: one frame of depth + the binary target mask,
# no Vis_t. Agrees.
register(MethodSpec("target_mask", "Target Mask", vis=False, image="target_mask", image_depth=True))

# TS (Table 1): "Besides, we construct a variant of [Zhong et al. 2021], namely TS, we employ the
# teacher-student learning framework to train the end-to-end RGB-D tracker. Unlike [Zhong et al.
# 2021], the teacher takes grounded agent-centric grid maps as input for obstacle avoidance instead
# of relative agent poses. To ensure a fair comparison, we avoid introducing the distracting player
# in any of the training environments." (rspt_jax/rl/distill.py has the whole design.)
#
# ts_teacher (run ``ts_teacher``, no row: it reads the ground truth): trained by PPO against the
# adversarial target in flexible_room on the *grounded* map (sensing.grounded_map: the exact layout
# around the true tracker pose, every cell known, the target not drawn; GridMapConfig.exclusion does
# not apply to it) and, with --gt-target (no --gt-occlusion), Vis_t of the true target position,
# found whenever the target is in the camera fan, behind obstacles too. Reading: "instead of
# relative agent poses" is read as the map replacing what the relative poses of the other agents
# (distractors; none here) and the obstacles told Zhong et al.'s teacher; the target's relative
# position still reaches the teacher, through Vis_t rather than drawn into the map (a literal
# reading, a map alone with the target drawn in it, is not implemented).
register(MethodSpec("ts_teacher", "TS teacher", map=True, gt_map=True))
# ts (run ``ts``, the Table 1 row): AD-VAT's CNN-LSTM on the last 4 RGB-D frames, nothing else,
# trained in flexible_room by imitating the frozen teacher (KL(teacher || student) on the states the
# student reaches: beta = 0; the target is the teacher run's, frozen) and evaluated as AD-VAT. No
# distractors. Agrees with the sentence above; the choices it leaves open are decided in
# rspt_jax/rl/distill.py.
register(MethodSpec("ts", "TS", vis=False, image="rgbd", image_depth=True, image_frames=True, teacher="ts_teacher"))
