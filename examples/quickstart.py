"""Quick start: fly the C-130A mission, propagate the SIGN-III covariance, read a budget.

    python examples/quickstart.py
"""

import numpy as np

from covins.covariance.outputs import output_budget, output_sigma
from covins.covariance.propagate import propagate
from covins.models import load_model
from covins.profile import fly, load_mission
from covins.units import from_si

flight = fly(load_mission("c130a"))                    # 28,950.5 s, 20 segments
model = load_model("sign3")                            # 50 states (seed Tables 5-7)
times = np.append(np.arange(0.0, flight.duration, 600.0), flight.duration)
result = propagate(model, flight, times)               # exact covariance and budget

cep = from_si(output_sigma(result, "cep_nm"), "nmi")
print(f"CEP after {times[-1] / 3600:.2f} h: {cep[-1]:.1f} nmi "
      f"({cep[-1] / (times[-1] / 3600):.1f} nmi/hr)")
budget = from_si(output_budget(result, "north_nm"), "nmi")
order = np.argsort(-budget)[:5]
print("largest contributions to the north position error at the end:")
for j in order:
    print(f"  {result.sources[j].name:32s} {budget[j]:8.2f} nmi")
