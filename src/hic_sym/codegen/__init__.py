"""Code generation plumbing, kept apart from the model: the C sources, their manifest and hash,
the compiler and the loader (``build``), the ctypes runtime, the float32 rewrite, and the target
(the cross-compiled firmware under QEMU)."""
