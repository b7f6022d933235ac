"""HLO instructions per call site of the closed loop's vector field in the files hlo.py wrote:
the op_name metadata up to ``vector_field``, counted.

    python count_sites.py circle_robust_value.hlo circle_robust_grad.hlo
"""
import re
import sys
from collections import Counter

for path in sys.argv[1:]:
    txt = open(path).read()
    c = Counter()
    for name in re.findall(r'op_name="([^"]+)"', txt):
        k = name.find("vector_field")
        if k >= 0:
            c[name[:k + 12].split("closed_call/", 1)[-1]] += 1
    print(f"== {path}: {len(txt) / 1e6:.1f} MB of HLO text, {sum(c.values())} instructions in the vector field")
    for site, count in c.most_common():
        print(f"{count:7d}  {site}")
