"""Offline reliance of the velocity-input CNN on its velocity input (eval1, expert states): the
measured velocity, another frame's, and at rest everywhere. In models/: PYTHONPATH=. python dagger/cnn/iter_6_velocity/velocity_reliance.py"""
import numpy as np, torch, json
from e2enav_train.data import load_split, prepare
from e2enav_train.onnx_import import import_model
from e2enav_train.predict import predict_torch
torch.set_num_threads(1)
m, st, _ = import_model('../data/dagger_vel_b/cnn/iter_6/model/cnn.json')
s = load_split('../data/default', 'eval1'); p = prepare(s, st)
w_true = s.cmd[:, 1]; v_true = s.cmd[:, 0]
hard = np.abs(w_true) >= 0.8; start = s.step < 8
def rep(name, vel):
    p.velocity = vel
    pr = predict_torch(m, p, 1024)
    se = ((pr - p.target) ** 2)
    w = pr[:, 1] * st['cmd_std'][1] + st['cmd_mean'][1]
    r = lambda mk: float(np.sqrt(np.mean((w[mk] - w_true[mk]) ** 2)))
    print(f"{name:<34} val MSE {se.mean():.4f}  ω RMSE all {r(np.ones_like(hard)):.3f} hard {r(hard):.3f} start-up {r(start):.3f}")
real = p.velocity.copy()
rep('measured velocity (real)', real)
rng = np.random.default_rng(0)
rep('velocity of a random other frame', real[rng.permutation(len(real))])
z = np.zeros_like(real); z[:] = ((np.zeros(2, np.float32) - np.asarray(st['cmd_mean'], np.float32)) / np.asarray(st['cmd_std'], np.float32))
rep('at rest (v = ω = 0) everywhere', z)
