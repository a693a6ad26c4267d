"""S1 of mesh cloning (thesis Algorithm 5, spec §1.2): scale, rotate and translate the patch
``P`` onto the ROI.

``x -> s R (x - c_P) + c_ROI`` with ``s = |dROI| / |dP|`` (boundary polygon lengths), ``R =
F_ROI F_P^T`` where each frame ``F = [e1 e2 e3]`` has ``e1`` along the first boundary pair
``v1 -> v2``, ``e3`` the area-weighted mean normal made orthogonal to ``e1`` and ``e2 = e3 x e1``
(right-handed), and ``c`` the vertex mean (or the area-weighted vertex mean).

The pairs also fix where both boundary walks start (``v1``) and their direction (``v1 -> v2``,
which must agree with the face orientation of both patches): :func:`orient_loop`. Without user
pairs, :func:`default_pair` takes on each loop the vertex furthest along a common direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError, MeshError
from ..ops.geometry import face_cross
from ..texture.boundary import loop_edges

CENTERS = ("mean", "area")


@dataclass(frozen=True)
class Alignment:
    """The similarity ``x -> scale * rotation @ (x - source_center) + target_center``.

    Attributes:
        scale: ``s`` (float); rotation: (3, 3) proper rotation; source_center, target_center: (3,).
    """

    scale: float
    rotation: torch.Tensor
    source_center: torch.Tensor
    target_center: torch.Tensor

    def apply(self, x: torch.Tensor) -> torch.Tensor:
        """(n, 3) positions of the patch -> (n, 3) aligned positions."""
        return self.scale * (x - self.source_center) @ self.rotation.T + self.target_center


def orient_loop(loop: torch.Tensor, pair, what: str) -> tuple[torch.Tensor, bool]:
    """``loop`` (n_b,) (face orientation) rolled to start at the pair's ``v1``.

    Args:
        pair: ``None`` (``v1 = loop[0]``, ``v2 = loop[1]``) or two adjacent boundary vertex ids
            ``(v1, v2)`` in the patch's own numbering (:func:`default_pair` picks one).
    Returns:
        the rolled loop and whether the pair ran against the face orientation (then ``v2`` is
        the new start, so the walk still follows the faces).
    Raises:
        InputError: the pair is not two adjacent boundary vertices.
    """
    if pair is None:
        return loop, False
    if len(pair) != 2:
        raise InputError(f"{what} pair must be two adjacent boundary vertex ids, got {pair!r}")
    pos = {int(v): k for k, v in enumerate(loop.tolist())}
    v1, v2 = (int(p) for p in pair)
    if v1 not in pos or v2 not in pos:
        raise InputError(f"{what} pair {pair!r} (ids local to the {what}, -1: outside it): both vertices must lie "
                         "on its boundary loop")
    n = loop.numel()
    k1, k2 = pos[v1], pos[v2]
    if (k1 + 1) % n == k2:
        return loop.roll(-k1), False
    if (k2 + 1) % n == k1:
        return loop.roll(-k2), True
    raise InputError(f"{what} pair {pair!r} (ids local to the {what}): the two vertices are not adjacent on its "
                     "boundary loop")


def default_pair(verts: torch.Tensor, faces: torch.Tensor, loop: torch.Tensor, direction=None) -> list[int]:
    """``[v1, v2]`` when the user gives no pair: ``v1`` the boundary vertex furthest along
    ``direction`` (3,) from the vertex mean, ``v2`` its successor in face orientation. ``None``:
    the coordinate axis most orthogonal to the patch's mean normal (so two patches modelled in
    the same pose pick corresponding starts)."""
    if direction is None:
        n = face_cross(verts, faces).sum(0)
        direction = torch.eye(3, dtype=verts.dtype)[int(n.abs().argmin())]
    d = torch.as_tensor(direction, dtype=verts.dtype).reshape(-1)
    if d.shape != (3,) or not bool(torch.isfinite(d).all()) or not float(d.norm()) > 0:
        raise InputError(f"direction must be three finite coordinates, not all 0, got {direction!r}")
    k = int(((verts[loop] - verts.mean(0)) @ d).argmax())
    return [int(loop[k]), int(loop[(k + 1) % loop.numel()])]


def oriented_loops(roi_loop: torch.Tensor, roi_pair, patch_loop: torch.Tensor, patch_pair
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Both loops rolled to their ``v1`` (:func:`orient_loop`).

    Raises:
        MeshError: ``problem="inconsistent_orientation"`` when one pair follows its faces and the
            other runs against them (the boundary correspondence would mirror the patch).
    """
    a, flip_a = orient_loop(roi_loop, roi_pair, "ROI")
    b, flip_b = orient_loop(patch_loop, patch_pair, "patch")
    if flip_a != flip_b:
        raise MeshError("inconsistent_orientation", "the ROI and patch boundary pairs run in opposite directions "
                        "relative to their faces (one pair follows the face orientation, the other against it); "
                        "swap one pair, or flip the patch's faces")
    return a, b


def frame(verts: torch.Tensor, faces: torch.Tensor, v1: int, v2: int, what: str) -> torch.Tensor:
    """(3, 3) orthonormal frame ``[e1 e2 e3]`` (columns) of a patch (spec §1.2 [D])."""
    e1 = verts[v2] - verts[v1]
    n = face_cross(verts, faces).sum(0)  # twice the vector area: the area-weighted normal
    e1 = e1 / e1.norm().clamp(min=1e-300)
    e3 = n - (n @ e1) * e1
    if not float(e3.norm()) > 1e-12 * max(float(n.norm()), 1e-300) or not float(n.norm()) > 0:
        raise MeshError("degenerate_patch", f"the {what} has no usable mean normal (zero vector area, or a "
                        "normal parallel to its first boundary edge); cannot build its frame")
    e3 = e3 / e3.norm()
    return torch.stack([e1, torch.linalg.cross(e3, e1), e3], 1)


def center(verts: torch.Tensor, faces: torch.Tensor, kind: str = "mean") -> torch.Tensor:
    """(3,) vertex mean (``"mean"``) or area-weighted vertex mean (``"area"``)."""
    if kind == "mean":
        return verts.mean(0)
    area = 0.5 * face_cross(verts, faces).norm(dim=1)
    w = verts.new_zeros(verts.shape[0]).index_add(0, faces.reshape(-1), area.repeat_interleave(3))
    return (w[:, None] * verts).sum(0) / w.sum().clamp(min=1e-300)


def align_patch(roi_verts: torch.Tensor, roi_faces: torch.Tensor, roi_loop: torch.Tensor,
                patch_verts: torch.Tensor, patch_faces: torch.Tensor, patch_loop: torch.Tensor,
                center_kind: str = "mean") -> Alignment:
    """S1: the similarity placing the patch onto the ROI.

    Args:
        roi_verts (n_R, 3), roi_faces (F_R, 3), roi_loop (b_R,): the ROI as a local disk mesh,
            its loop rolled to ``v1`` (:func:`oriented_loops`); same for the patch.
        center_kind: ``"mean"`` or ``"area"``.
    """
    if center_kind not in CENTERS:
        raise InputError(f"center must be one of {CENTERS}, got {center_kind!r}")
    scale = float(loop_edges(roi_verts, roi_loop).sum() / loop_edges(patch_verts, patch_loop).sum())
    f_roi = frame(roi_verts, roi_faces, int(roi_loop[0]), int(roi_loop[1]), "ROI")
    f_p = frame(patch_verts, patch_faces, int(patch_loop[0]), int(patch_loop[1]), "patch")
    return Alignment(scale, f_roi @ f_p.T, center(patch_verts, patch_faces, center_kind),
                     center(roi_verts, roi_faces, center_kind))
