"""Monte Carlo campaigns: dispersed flights of a manoeuvre stepped as one batch (uses sim/ and rom/)."""
from .config import CampaignConfig, Dispersion, load_campaign_config
from .run import CampaignResult, draw_dispersions, fly_batch, run_campaign

__all__ = ["CampaignConfig", "Dispersion", "load_campaign_config", "CampaignResult", "draw_dispersions",
           "fly_batch", "run_campaign"]
