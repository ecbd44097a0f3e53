//! Control-affine systems, the chain of integrators, exact zero-order-hold discretisation and its adjoint, LQR.
