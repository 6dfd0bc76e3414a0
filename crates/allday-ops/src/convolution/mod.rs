//! Convolutions: the conv2d op and its ELU / batch-norm fusions, the direct (AVX2 / AVX-512) kernels, the im2col + GEMM kernels and the GEMM itself.

pub(crate) mod conv;
pub(crate) mod conv_batch_norm;
pub(crate) mod conv_direct;
pub(crate) mod conv_kernels;
pub(crate) mod matmul;
