# Natural frequencies of the gear-set model (Sondkar & Kahraman 2013, Table 3 style).

std_msgs/Header header
string gearset_name        # name field of the gear-set file
string gearset_sha256      # SHA-256 of the gear-set file bytes the model came from
uint32 dof                 # number of degrees of freedom, 18 (N + 3)
uint32 rigid_body_modes    # count of zero-frequency modes allowed by the supports
ElasticMode[] modes        # elastic mode groups, ascending frequency
