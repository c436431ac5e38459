from sb3_cpesfa.sfgpi_sac.sfgpi_sac import SFGPISAC

__all__ = ["SFGPISAC"]
