"""Export of trained spiking policies to neuromorphic formats (NIR)."""

from uav_snn_rl.export.nir_export import (
    FORMS,
    action_from_membrane,
    export_actor_to_nir,
    run_snntorch,
    to_snntorch,
    write_nir,
)

__all__ = ["FORMS", "action_from_membrane", "export_actor_to_nir", "run_snntorch", "to_snntorch", "write_nir"]
