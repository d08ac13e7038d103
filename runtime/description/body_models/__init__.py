"""Shipped body models (ISO/TS 15066 Annex A as open sources reproduce it): data, read by `nullimpact.description.body_model`."""
