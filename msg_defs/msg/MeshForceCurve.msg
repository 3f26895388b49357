# Maximum dynamic mesh-force amplitude of one mesh over the mesh-frequency grid.

string name                # e.g. "sun-planet-1-left", "ring-planet-3-right"
float64[] amplitude_n      # peak |F(t)| of the periodic waveform over one mesh cycle [N]
