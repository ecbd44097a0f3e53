//! A differentiable dense QP layer: active-set forward, KKT-adjoint backward, structured ECBF-QP fast path, clarabel adapter.
