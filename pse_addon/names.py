"""Names of everything the extension creates, so that re-running and clearing
find exactly what an earlier run made (and nothing else)."""

PREFIX = "PSE_"
SHAPE_KEY = "PSE_{:04d}"                 # variant shape keys, frame f shows PSE_000f
RESTRAINED_KEY = "PSE_R_{:04d}"          # the same variants in their restrained state (compliant studies)
BASIS = "Basis"
DEV_ATTRIBUTE = "PSE_dev_{}"             # per-variant deviation / limit, picked by frame
DEV_FREE_ATTRIBUTE = "PSE_devfree_{}"    # the free state's, beside a restrained study's
DEVIATION = "PSE_deviation"              # colour of the variant on screen (written by Geometry Nodes)
RISK = "PSE_risk"                        # colour: exceedance probability
STD = "PSE_std"                          # colour: standard deviation / limit
NOMINAL = "PSE_nominal"                  # the nominal positions (display exaggeration)
NORMAL = "PSE_normal"                    # the nominal normals (the heat map computed from the shape)
INV_UPPER = "PSE_inv_upper"              # 1 / upper limit, per scene unit (0: not required)
INV_LOWER = "PSE_inv_lower"              # 1 / |lower limit|, per scene unit
STAT_ATTRIBUTES = ("PSE_dev_mean", "PSE_dev_std", "PSE_dev_min", "PSE_dev_max", "PSE_exceed_prob")
INFLUENCE_GROUP = "PSE_P{}_{}_{}"        # vertex group of control point (i, j, k)
HEATMAP_MODIFIER = "PSE heat map"
NLA_TRACK = "PSE variants"               # NLA track (and strip) that plays the variant keys
NLA_TRACK_RESTRAINED = "PSE variants (restrained)"
FIT_KEY = "PSE_fit"                      # shape key of the fitted measured part
FIT_KEYS = "fit"                         # its role in the record of scene/made.py
FIT_RESIDUAL = "PSE_fit_residual"        # per-vertex residual of the fit, mm
FIT_COLOR = "PSE_fit_color"              # colour: |residual| / its maximum
RESULTS = "pse_results"                  # ID property holding the stored study
FIXTURE_FIELDS = "pse_fixture_fields"    # a restrained study's influence fields S (N V 3,) float32, beside it
CONFIG = "pse_config"                    # ID property: the whole study configuration (JSON)
LEGEND = "pse_legend"                    # ID property: what the render legends say (JSON)
STASH = "pse_stash"                      # ID property: scene settings a study changed, restored by Clear
MARK = "pse_variation"                   # ID property on every datablock the extension creates
MADE_BASIS = "pse_made_basis"            # ID property: the extension added the part's Basis shape key
PART = "pse_part"                        # ID property of a part's helper objects (lattices, zones, nets...): its name


def lattice_name(part_name: str) -> str:
    return f"{part_name}_PSE_envelope"


def zones_name(part_name: str) -> str:
    return f"{part_name}_PSE_zones"


def action_name(part_name: str) -> str:
    return f"{part_name}_PSE_variants"


def lattice_action_name(part_name: str) -> str:
    return f"{part_name}_PSE_envelope_variants"


def marker_name(part_name: str, kind: str, label: str) -> str:
    return f"{part_name}_PSE_{kind.lower()}_{label}"


def edit_lattice_name(part_name: str) -> str:
    return f"{part_name}_PSE_edit_net"


def ghost_name(part_name: str) -> str:
    return f"{part_name}_PSE_nominal"


def heatmap_group_name(part_name: str) -> str:
    return f"{part_name}_PSE_heatmap"

# Edit Control Net, the legend, the nets, the zone spheres, imported decks and the turntable.
EDIT_KEY = "PSE_edit"  # the live edit (temporary)
EDIT_KEYS = "edit"  # its role in the record of scene/made.py
KEPT_EDIT_KEY = "PSE_edit_{:03d}"  # an edit kept by End Edit (Keep)
EDIT_COLOR = "PSE_edit_color"  # colour: the edit's deviation / limit
EDITS = "pse_edits"  # ID property (JSON): rho, inside and dP of every kept edit
LEGEND_OBJECT = "PSE_legend"
LEGEND_COLOR = "PSE_legend_color"
LEGEND_RHO = "PSE_legend_rho"
NET_COLOR = "PSE_net_color"
NET_DP_ATTRIBUTE = "PSE_dP_{}"
ZONE_POINT = "PSE_point"  # int attribute: the control point (engine index J) a vertex belongs to
ZONE_COLOR = "PSE_zone_color"
NODE_ID = "cae_node_id"  # int point attribute: the deck's node ID of each vertex
ELEMENT_ID = "cae_element_id"  # int face attribute: the deck's element ID of each face
SOURCE_DECK = "pse_source_deck"  # object property: the deck a part was imported from
IMPORT_NOTES = "pse_import_notes"  # object property: what the import left out, in words
SOURCE_MESH = "pse_source_mesh"  # object property: the mesh file (STL, OBJ, PLY) a part was imported from
ASSEMBLY = "pse_assembly"                # object property: the assembly a part object belongs to (its name)
ASSEMBLY_FRAME = "PSE_assembly_frame"    # the hidden point cloud of every part that frames the renders
ASSEMBLY_MARKERS = "PSE assembly markers"  # collection of the locators', clamps' and joints' markers
CAMERA = "PSE_camera"
PIVOT = "PSE_turntable"
WORLD = "PSE_world"                      # the world of a render scene that had none
SUN = "PSE_sun"                          # Cycles renders: the key light
ENCODE_SCENE = "PSE_encode"              # the temporary scene that encodes turntable.mp4
PLAIN_COLOR = "PSE_plain"                # the envelope view's plain colour (temporary)
