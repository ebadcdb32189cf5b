"""What every body layer of the library shares: joint regressors, weight sums, loading.

:class:`~kornia_tpose.body.smpl.SMPL` and :class:`~kornia_tpose.body.anny.AnnyBody`
keep extra joint sets (H36M's 17 joints, LSP's 14, COCO's 17, ...) as ``(K, N)``
buffers named ``regressor_<name>``, so that they follow ``.to(...)`` and are listed by
``state_dict()``; :class:`BodyBase` holds the registration, the names and the
regression once, with the skinning weights' row sums (kept by the model's kernel
cache) and the loading of state dicts that earlier versions wrote. A user's body
does not need it: the structural
:class:`~kornia_tpose.body.protocol.BodyModel` protocol is what the library asks for.
"""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.body.lbs import regress_joints
from kornia_tpose.core.check import check_floating, check_shape
from kornia_tpose.core.precision import own_precision

__all__ = ["BodyBase"]


class BodyBase(nn.Module):
    """A body layer's named joint regressors (a base for the library's bodies).

    Subclasses call ``super().__init__()`` first and define ``num_vertices``,
    ``lbs_weights`` ``(N, J)`` and ``_kernels`` (their
    :class:`~kornia_tpose.kernels.KernelCache`), which :attr:`weight_sums` reads.
    """

    #: A hint appended to the error for an unknown regressor name.
    _regressor_hint: str = ""
    #: Buffers that earlier versions kept in ``state_dict`` and that are now derived
    #: from the others (and kept by the model's kernel cache): dropped on load, so
    #: that a ``state_dict`` saved by an earlier version loads strictly.
    _derived_buffers: tuple[str, ...] = ("weight_sums",)

    def __init__(self) -> None:
        super().__init__()
        self._regressor_names: list[str] = []

    @property
    def weight_sums(self) -> torch.Tensor:
        """``(N,)`` the row sums of the skinning weights ``lbs_weights``, as they are now.

        Kept between calls by the model's :class:`~kornia_tpose.kernels.KernelCache`
        (``_kernels``) and remade after an in-place change of the weights (see
        :mod:`kornia_tpose.kernels.cache`).
        """
        return self._kernels.weight_sums(self.lbs_weights)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        for name in self._derived_buffers:
            state_dict.pop(prefix + name, None)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _register_regressor(self, name: str, matrix: torch.Tensor) -> None:
        """Keep ``matrix`` ``(K, N)`` as the buffer ``regressor_<name>`` (replacing one)."""
        self.register_buffer(f"regressor_{name}", matrix)
        if name not in self._regressor_names:
            self._regressor_names.append(name)

    @property
    def joint_regressor_names(self) -> list[str]:
        """The names :meth:`regress_joints` knows, in the order they were registered."""
        return list(self._regressor_names)

    def regress_joints(self, vertices: torch.Tensor, regressor_name: str) -> torch.Tensor:
        """Joints ``(B, K, 3)`` from ``vertices`` ``(B, N, 3)`` with a named regressor.

        The joints are in the vertices' dtype, under ``torch.autocast`` too (the
        product runs with autocast off, see :mod:`kornia_tpose.core.precision`).

        Args:
            vertices: ``(B, N, 3)`` floating-point vertices of this model's mesh.
            regressor_name: the name of a registered regressor (one of
                :attr:`joint_regressor_names`).

        Returns:
            ``(B, K, 3)`` joints, ``K`` the regressor's number of rows.

        Raises:
            KeyError: ``regressor_name`` is not one of :attr:`joint_regressor_names`.
            TypeError: ``vertices`` is not a floating-point tensor.
            ShapeError: ``vertices`` is not ``(B, N, 3)`` with ``N`` the model's
                number of vertices.
        """
        if regressor_name not in self._regressor_names:
            raise KeyError(
                f"regressor_name: no joint regressor named {regressor_name!r}; known: "
                f"{self._regressor_names}{self._regressor_hint}"
            )
        check_floating(vertices, "vertices")
        check_shape(vertices, ["B", self.num_vertices, 3], "vertices")
        matrix = getattr(self, f"regressor_{regressor_name}")
        with own_precision(vertices):
            return regress_joints(matrix.to(vertices.dtype), vertices)
