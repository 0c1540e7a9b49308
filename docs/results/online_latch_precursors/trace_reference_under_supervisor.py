"""Per-step trace of the trained latch reference under the scripted supervisor (reference chunks, supervisor as the
human, no refiner): success, failure, human steps and the alarms that made it take over, per episode.
Usage: python trace_reference_under_supervisor.py EPISODES SEED on|off   (off: --env.supervisor_latch_precursors=false)"""
import json, os, sys, types
import numpy as np
from lerobot_torl.rl.online.sim import build_latchbox
from lerobot_torl.envs.physics import GRIPPER_CATEGORIES, STATIC_CATEGORIES

cfg = types.SimpleNamespace(task="latch", seed=int(sys.argv[2]) if len(sys.argv) > 2 else 5, reference_path=os.environ.get("REFERENCE", "/tmp/lt/train/torl/checkpoints/001500/pretrained_model"),
                            token_encoder_path=os.environ.get("TOKEN_ENCODER", "/tmp/lt/token_encoder"), z_vla_dim=None, image_height=48, image_width=64, supervisor_latch_precursors=(sys.argv[3] != "off") if len(sys.argv) > 3 else True,
                            routing="ground_truth", estimator_path=None, device="cpu")  # no refiner here: the window only marks chunks
env, ref, dims = build_latchbox(cfg, "latch_lock")
import torch; torch.set_num_threads(1)
sup = env.supervisor
trace = []
orig_act = sup.act
def act(obs, info, pa):
    a, h = orig_act(obs, info, pa)
    ph = env.env.physics
    st = np.asarray(obs["environment_state"])
    tcp = ph.tcp_pos.copy(); bar = ph.site_pos("latch_bar_center").copy()
    trace.append(dict(t=len(trace), d_bar=float(np.linalg.norm(tcp - bar)), rel=(tcp - bar).round(4).tolist(), open=float(obs["agent_pos"][6]),
                      cmd_open=float(pa[6]), exec_open=float(a[6]), pad=float(max(obs["wrench"][2], obs["wrench"][8])),
                      padmin=float(min(obs["wrench"][2], obs["wrench"][8])),
                      static=float(ph.force_between(GRIPPER_CATEGORIES, STATIC_CATEGORIES)), angle=float(ph.latch_angle),
                      touch=bool(ph.gripper_touching("latch")), pinch=bool(ph.pinched("latch")), human=bool(h), alarm=sup.alarm,
                      jump=float(np.max(np.abs(np.asarray(pa[:6]) - obs["agent_pos"][:6])))))
    return a, h
sup.act = act
n = int(sys.argv[1]) if len(sys.argv) > 1 else 10
out = []
for ep in range(n):
    trace.clear()
    obs = env.reset(seed=20000 + ep); ref.reset()
    while True:
        q = ref.query(obs)
        obs, o = env.execute(q.a_ref)
        if o.terminated or o.truncated: break
    out.append(dict(seed=20000 + ep, success=o.success, failure=o.info["failure"], steps=env.steps, trace=list(trace)))
    al = [t["alarm"] for i, t in enumerate(trace) if t["human"] and (i == 0 or not trace[i-1]["human"])]; print(ep, o.success, o.info["failure"], env.steps, "human", sum(t["human"] for t in trace), al, flush=True)
json.dump(out, open(f"trace_{cfg.seed}_{sys.argv[3] if len(sys.argv) > 3 else 'on'}.json", "w"))
