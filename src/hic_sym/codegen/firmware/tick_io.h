/* hic_sym: the buffers of one hic_tick call, shared by replay.c and host_timing.c. Every input from
 * its default (the paper's gains), S = diag(1, 0) (the HIC study), the state read from xs (zeroed
 * here) and written to xs_next. Include after hic_tick.h (or hic_tick_f32.h) and hic_tick_replay.h. */
#ifndef HIC_TICK_IO_H
#define HIC_TICK_IO_H

static void hic_tick_io(casadi_real *in, const casadi_real **arg, casadi_real *res_buf, casadi_real **res,
                        casadi_real *xs, casadi_real *xs_next) {
  int i, pos = 0;
  for (i = 0; i < hic_tick_SZ_ARG && i < (int)hic_tick_n_in(); ++i) {
    const casadi_int *sp = hic_tick_sparsity_in(i);
    int nnz = (int)(sp[0] * sp[1]), j;
    for (j = 0; j < nnz; ++j) in[pos + j] = (casadi_real)hic_tick_default_in(i);
    arg[i] = in + pos;
    pos += nnz;
  }
  in[HIC_REPLAY_S_OFFSET + 1] = 0; /* S = diag(1, 0): the HIC study */
  arg[HIC_REPLAY_XS_INPUT] = xs;
  pos = 0;
  for (i = 0; i < (int)hic_tick_n_out(); ++i) {
    const casadi_int *sp = hic_tick_sparsity_out(i);
    res[i] = res_buf + pos;
    pos += (int)(sp[0] * sp[1]);
  }
  res[HIC_REPLAY_XS_OUTPUT] = xs_next;
  for (i = 0; i < HIC_REPLAY_NXS; ++i) xs[i] = 0;
}

#endif
