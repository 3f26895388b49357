# Predicted dynamic mesh-force spectra (Figs. 6-7 of Sondkar & Kahraman 2013).

std_msgs/Header header
string gearset_sha256              # SHA-256 of the gear-set file the prediction came from
float64 stagger_rad                # right-to-left stagger phase gamma_stg [rad]
string damping_model               # "modal" (constant zeta) or "proportional" (C = eps K + eta M)
float64 modal_damping_ratio        # zeta [-], used when damping_model == "modal"
float64 stiffness_damping_s        # epsilon [s], used when damping_model == "proportional"
float64 mass_damping_per_s         # eta [1/s], used when damping_model == "proportional"
uint32 harmonics                   # number of transmission-error harmonics L summed
float64[] mesh_frequency_hz        # mesh-frequency grid [Hz]
MeshForceCurve[] meshes            # one curve per mesh, 4N in all (sun/ring x planet x left/right)
