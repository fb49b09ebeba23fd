// The e-stop reset, from the header and the round page: deliberate, confirmed, separate from
// resume, and it moves nothing (the rig ends idle, or paused with its round to resume).
import { api, flash } from "./api.js";

export async function resetRigs(rigIds) {
  if (!rigIds.length) { flash("No rig has a latched e-stop or fault", true); return false; }
  if (!confirm(`Reset the e-stop of rig ${rigIds.join(", ")}? Nothing moves: a round stays paused until you resume it.`)) return false;
  const results = await Promise.allSettled(rigIds.map((id) => api("POST", `/api/rigs/${encodeURIComponent(id)}/reset`)));
  const failed = results.filter((r) => r.status === "rejected");
  if (failed.length) flash(`Reset refused: ${failed[0].reason.message}`, true);
  else flash(`E-stop reset on rig ${rigIds.join(", ")}: the rig is idle or paused`);
  return !failed.length;
}
