// The camps' colours in the browser pages: the console's node list, map and camera boxes, and the referee's
// picture-in-picture (a camp without a colour of its own gets one of the palette, the same one every time).

const CAMP_COLORS: Record<string, string> = { red: "#e03c31", blue: "#2f6fdf", green: "#2da44e", external: "#8250df" };
const PALETTE = ["#bf8700", "#0a7ea4", "#d63384", "#57606a"];

export function campColor(camp: string): string {
  if (CAMP_COLORS[camp]) return CAMP_COLORS[camp];
  let h = 0; for (const c of camp) h = (h * 31 + c.charCodeAt(0)) >>> 0;
  return PALETTE[h % PALETTE.length];
}
