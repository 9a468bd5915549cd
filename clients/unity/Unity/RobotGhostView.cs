// The arm in the headset: GetRobotModel's collision shapes (capsules and the gripper's box) as
// Unity primitives, one GameObject per link, placed from link poses the server answers in WORLD
// (Unity coordinates). PlayPreview shows the ghost robot of a candidate or trajectory (Preview
// with OutputFrame = Frame.World); the tool marker follows the real arm's tool pose (WatchRobot
// with OutputFrame = Frame.World). No client-side kinematics or inverse calibration: the only
// conversion is the fixed handedness map of link-local geometry (UnityPose.Local*).
//
// Needs a calibrated UNITY_LEFT_HANDED session (CandidatePathsView opens one).

using System.Collections;
using System.Collections.Generic;
using System.Threading;
using System.Threading.Tasks;
using Holoplan.Unity;
using Holoplan.V1;
using UnityEngine;

/// <summary>Draws the session's arm from WORLD link poses.</summary>
[RequireComponent(typeof(CandidatePathsView))]
public sealed class RobotGhostView : MonoBehaviour
{
    [Tooltip("Material of the ghost robot (a transparent one reads as a preview).")]
    public Material ghostMaterial;
    [Tooltip("Follows the real arm's tool pose (optional).")]
    public Transform toolMarker;
    [Tooltip("Ghost frames asked of Preview.")]
    public int previewSamples = 30;

    private CandidatePathsView view;
    private RobotModelInfo model;
    private readonly List<Transform> links = new List<Transform>();
    private CancellationTokenSource watching;
    private Coroutine playing;

    private void Awake() => view = GetComponent<CandidatePathsView>();

    private void OnDestroy() => watching?.Cancel();

    /// <summary>Builds the ghost's links from the model (once per session).</summary>
    private async Task EnsureModel()
    {
        if (model != null)
        {
            return;
        }
        model = await view.Connection.RobotModelAsync(view.SessionId);
        foreach (var link in model.Links)
        {
            var go = new GameObject($"ghost {link.Name}");
            go.transform.SetParent(transform, false);
            foreach (var shape in link.Shapes)
            {
                AddShape(go.transform, shape);
            }
            go.SetActive(false);
            links.Add(go.transform);
        }
    }

    private void AddShape(Transform link, LinkShape shape)
    {
        GameObject primitive;
        switch (shape.ShapeCase)
        {
            case LinkShape.ShapeOneofCase.Capsule:
                // Unity's capsule runs along its local y: the shape's z axis, mapped.
                primitive = GameObject.CreatePrimitive(PrimitiveType.Capsule);
                float r = (float)shape.Capsule.RadiusM;
                float h = (float)shape.Capsule.HalfHeightM;
                // The primitive is 2 high (caps included) and 1 wide.
                primitive.transform.localScale = new UnityEngine.Vector3(2 * r, h + r, 2 * r);
                break;
            case LinkShape.ShapeOneofCase.Box:
                primitive = GameObject.CreatePrimitive(PrimitiveType.Cube);
                var (hx, hy, hz) = UnityPose.LocalHalfExtents(shape.Box.HalfExtents);
                primitive.transform.localScale = new UnityEngine.Vector3(2 * hx, 2 * hy, 2 * hz);
                break;
            default:
                return;
        }
        primitive.name = shape.Name;
        Destroy(primitive.GetComponent<Collider>()); // a picture, not something to grab
        if (ghostMaterial != null)
        {
            primitive.GetComponent<Renderer>().material = ghostMaterial;
        }
        primitive.transform.SetParent(link, false);
        var (px, py, pz) = UnityPose.LocalPosition(shape.LinkFromShape.PositionM);
        var (qx, qy, qz, qw) = UnityPose.LocalRotation(shape.LinkFromShape.Orientation);
        primitive.transform.localPosition = new UnityEngine.Vector3(px, py, pz);
        primitive.transform.localRotation = new UnityEngine.Quaternion(qx, qy, qz, qw);
    }

    /// <summary>Places link <paramref name="i"/> at a WORLD pose.</summary>
    private void Place(int i, Holoplan.V1.Pose world)
    {
        var (x, y, z) = UnityPose.Position(world);
        var (qx, qy, qz, qw) = UnityPose.Rotation(world);
        links[i].SetPositionAndRotation(
            new UnityEngine.Vector3(x, y, z), new UnityEngine.Quaternion(qx, qy, qz, qw));
        links[i].gameObject.SetActive(true);
    }

    /// <summary>Plays the ghost robot of a candidate of the current plan.</summary>
    public async Task PlayPreview(string candidateId)
    {
        await EnsureModel();
        var preview = await view.Connection.Client.PreviewAsync(new PreviewRequest
        {
            SessionId = view.SessionId,
            CandidateId = candidateId,
            Samples = (uint)previewSamples,
            OutputFrame = Frame.World, // link poses in Unity coordinates
        });
        if (playing != null)
        {
            StopCoroutine(playing);
        }
        playing = StartCoroutine(Play(preview));
    }

    private IEnumerator Play(PreviewResponse preview)
    {
        // Link poses come in PreviewResponse.link_names order, which is the model's link order.
        float started = Time.time;
        foreach (var frame in preview.Frames)
        {
            while (Time.time - started < frame.TimeS)
            {
                yield return null;
            }
            for (int i = 0; i < frame.LinkPoses.Count && i < links.Count; i++)
            {
                Place(i, frame.LinkPoses[i]);
            }
            if (frame.Colliding)
            {
                Debug.Log($"holoplan: the ghost collides at {frame.TimeS:F2} s: {frame.Collision}");
            }
        }
    }

    /// <summary>Moves the tool marker with the real arm until the view goes away.</summary>
    public async Task FollowTool()
    {
        if (toolMarker == null)
        {
            return;
        }
        watching?.Cancel();
        watching = new CancellationTokenSource();
        var cancel = watching.Token;
        try
        {
            using var call = view.Connection.Client.WatchRobot(new WatchRobotRequest
            {
                SessionId = view.SessionId,
                MaxRateHz = 30,
                OutputFrame = Frame.World, // the tool pose in Unity coordinates
            }, cancellationToken: cancel);
            while (await call.ResponseStream.MoveNext(cancel))
            {
                var tool = call.ResponseStream.Current.ToolPose;
                if (tool == null)
                {
                    continue; // the robot reports another joint count than the model
                }
                var (x, y, z) = UnityPose.Position(tool);
                var (qx, qy, qz, qw) = UnityPose.Rotation(tool);
                toolMarker.SetPositionAndRotation(
                    new UnityEngine.Vector3(x, y, z), new UnityEngine.Quaternion(qx, qy, qz, qw));
            }
        }
        catch (Grpc.Core.RpcException e) when (e.StatusCode != Grpc.Core.StatusCode.Cancelled)
        {
            // FAILED_PRECONDITION "output_frame is WORLD: ..." before a calibration; a new
            // Calibrate needs a new stream (a stream keeps the calibration it opened with).
            Debug.LogError($"holoplan: WatchRobot: {e.StatusCode}: {e.Status.Detail}");
        }
    }
}
