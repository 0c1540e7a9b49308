import csv, json, collections, sys
from pathlib import Path
v = sys.argv[1]
d = Path('/tmp/lt/online') / v
r = list(csv.DictReader(open(d / 'episodes.csv')))
on = [e for e in r if e['phase'] == 'online']
def agg(x):
    st = sum(int(e['steps']) for e in x); hs = sum(int(e['human_steps']) for e in x)
    return dict(n=len(x), succ=sum(e['success'] == 'True' for e in x), hsr=round(hs / max(st, 1), 3),
                takeovers=round(sum(int(e['interventions']) for e in x) / max(len(x), 1), 2))
q = len(on) // 4
print(v, 'online total', agg(on))
for i in range(4):
    print('  quarter', i + 1, agg(on[i * q:(i + 1) * q] if i < 3 else on[3 * q:]))
f = [json.loads(l) for l in open(d / 'failures.jsonl')]
for ph in ('eval_reference', 'eval_refiner'):
    x = [e for e in f if e['phase'] == ph]
    for k in range(0, len(x), 30):
        print(' ', ph, 'block', k // 30, dict(collections.Counter('success' if e['success'] else (e['failure'] or 'timeout') for e in x[k:k+30])))
print(json.load(open(d / 'summary.json')))
